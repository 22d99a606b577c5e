"""The ANN inverse model of the paper: (x, y, z) platform target -> the robot's tendon tensions.

Modules, one concept each:

- ``architecture``: layer sizes + activations (``Architecture``) and the numpy forward pass.
- ``normalization``: per-feature affine scaling of inputs and outputs (``Normalization``).
- ``workspace``: the training domain (``TrainingDomain``: bounding box + convex hull of the training
  positions) used to flag extrapolation.
- ``split``: the seeded 70 / 15 / 15 train / validation / test split.
- ``network``: the torch ``nn.Module`` for an ``Architecture`` (the only torch user with ``training``).
- ``training``: the training loop with early stopping (``train_model``).
- ``model_file``: the on-disk format (one ``.npz``, numpy-only, checksummed).
- ``model``: ``InverseModel``: load + numpy inference, the runtime API.
- ``evaluation``: tension error, position error after re-simulation, timing.
- ``plots`` / ``report``: PNG figures and JSON + markdown reports.
The ANN benchmark (``pcr bench ann``) lives in :mod:`pcr_core.bench.ann`.

Nothing here imports torch at package import time; ``InverseModel`` never needs torch.
"""
