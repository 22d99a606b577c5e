"""Training the inverse ANN on a forward dataset: positions (m) -> tensions (N).

Recipe (defaults = the shipped model): converged samples only; seeded 70/15/15 split; inputs and
outputs standardised with training-split statistics; MSE loss on the standardised outputs; Adam
(lr 1e-3), mini-batches of 32 reshuffled each epoch by a seeded generator; after every epoch the
train and validation MSE are evaluated in physical units (N^2, mean over samples and the robot's
tensions); early stopping on the validation MSE with ``patience`` epochs; the weights of the best
epoch are kept. Epochs are counted from 1. CPU, float64, one thread,
``torch.use_deterministic_algorithms(True)``: the same data + seed give the same weights.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from pcr_core.errors import PCRInputError
from pcr_core.learning.architecture import PAPER_ARCHITECTURE, Architecture
from pcr_core.learning.normalization import Normalization
from pcr_core.learning.split import PAPER_FRACTIONS, Split, split_indices
from pcr_core.paper import PAPER


@dataclass(frozen=True)
class TrainConfig:
    seed: int = 0
    architecture: Architecture = PAPER_ARCHITECTURE
    fractions: tuple = PAPER_FRACTIONS
    max_epochs: int = 2000
    patience: int = 100
    learning_rate: float = 1e-3
    batch_size: int = 32
    weight_decay: float = 0.0

    def __post_init__(self):
        if self.max_epochs < 1 or self.patience < 1 or self.batch_size < 1:
            raise PCRInputError("max_epochs, patience and batch_size must be >= 1")
        if not (self.learning_rate > 0 and np.isfinite(self.learning_rate)):
            raise PCRInputError("learning rate must be finite and > 0")
        if not (self.weight_decay >= 0 and np.isfinite(self.weight_decay)):
            raise PCRInputError("weight decay must be finite and >= 0")

    def to_dict(self) -> dict:
        return {
            "seed": self.seed,
            "architecture": self.architecture.to_dict(),
            "split_fractions": list(self.fractions),
            "max_epochs": self.max_epochs,
            "patience": self.patience,
            "optimizer": "adam",
            "learning_rate": self.learning_rate,
            "batch_size": self.batch_size,
            "weight_decay": self.weight_decay,
            "loss": "mse on standardised tensions",
            "early_stopping": "validation MSE (N^2), best epoch kept",
        }


@dataclass
class TrainResult:
    weights: list
    biases: list
    input_norm: Normalization
    output_norm: Normalization
    split: Split
    rows: np.ndarray  # dataset row of each sample used (converged rows), split indexes into this
    best_epoch: int
    best_val_mse: float  # N^2
    epochs_run: int
    history: dict = field(default_factory=dict)  # train_mse_n2, val_mse_n2 per epoch
    wall_time_s: float = 0.0
    torch_version: str = ""

    def summary(self) -> dict:
        return {
            "best_epoch": self.best_epoch,
            "best_val_mse_n2": self.best_val_mse,
            "best_train_mse_n2": float(self.history["train_mse_n2"][self.best_epoch - 1]),
            "epochs_run": self.epochs_run,
            "wall_time_s": self.wall_time_s,
            "torch_version": self.torch_version,
            "split_sizes": self.split.sizes(),
        }


def training_rows(converged: np.ndarray) -> np.ndarray:
    """Dataset rows used for learning: the converged samples, in dataset order."""
    return np.flatnonzero(np.asarray(converged, bool)).astype(np.int64)


def train_model(
    positions: np.ndarray,
    tensions: np.ndarray,
    converged: np.ndarray,
    config: TrainConfig = TrainConfig(),
    progress: bool = True,
) -> TrainResult:
    """Train on dataset arrays; see the module docstring. Positions (N, 3) m, tensions (N, n_tensions) N."""
    import torch

    from pcr_core.learning.network import build_network, extract_weights

    pos = np.asarray(positions, np.float64)
    ten = np.asarray(tensions, np.float64)
    arch = config.architecture
    if pos.ndim != 2 or pos.shape[1] != arch.n_inputs or ten.shape != (pos.shape[0], arch.n_outputs):
        raise PCRInputError(f"positions {pos.shape} / tensions {ten.shape} do not fit {arch.describe()}")
    rows = training_rows(converged)
    if rows.size < 10:
        raise PCRInputError(f"only {rows.size} converged samples; need at least 10 to train")
    x_all, y_all = pos[rows], ten[rows]
    if not (np.all(np.isfinite(x_all)) and np.all(np.isfinite(y_all))):
        raise PCRInputError("dataset contains non-finite converged samples")
    split = split_indices(rows.size, config.seed, config.fractions)
    in_norm = Normalization.fit(x_all[split.train])
    out_norm = Normalization.fit(y_all[split.train])

    threads = torch.get_num_threads()
    det = torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    t0 = time.perf_counter()
    try:
        torch.manual_seed(int(config.seed))
        gen = torch.Generator().manual_seed(int(config.seed))
        net = build_network(arch)
        opt = torch.optim.Adam(net.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
        xt = torch.as_tensor(in_norm.normalize(x_all[split.train]))
        yt = torch.as_tensor(out_norm.normalize(y_all[split.train]))
        xv = torch.as_tensor(in_norm.normalize(x_all[split.val]))
        y_train_phys = y_all[split.train]
        y_val_phys = y_all[split.val]
        scale = out_norm.scale
        offset = out_norm.offset

        def phys_mse(x, y_true):
            with torch.no_grad():
                pred = net(x).numpy() * scale + offset
            return float(np.mean((pred - y_true) ** 2))

        hist_train, hist_val = [], []
        best = (np.inf, 0, None)
        n_train = xt.shape[0]
        from tqdm import tqdm

        bar = tqdm(
            range(1, config.max_epochs + 1),
            desc="pcr train",
            unit="epoch",
            disable=not progress,
            dynamic_ncols=True,
        )
        epoch = 0
        for epoch in bar:
            net.train()
            perm = torch.randperm(n_train, generator=gen)
            for start in range(0, n_train, config.batch_size):
                idx = perm[start : start + config.batch_size]
                opt.zero_grad(set_to_none=True)
                loss = torch.mean((net(xt[idx]) - yt[idx]) ** 2)
                loss.backward()
                opt.step()
            net.eval()
            tr = phys_mse(xt, y_train_phys)
            va = phys_mse(xv, y_val_phys)
            hist_train.append(tr)
            hist_val.append(va)
            if va < best[0]:
                best = (va, epoch, [p.detach().clone() for p in net.parameters()])
            bar.set_postfix(train=f"{tr:.4g}", val=f"{va:.4g}", best=f"{best[0]:.4g}@{best[1]}")
            if epoch - best[1] >= config.patience:
                break
        bar.close()
        with torch.no_grad():
            for p, b in zip(net.parameters(), best[2]):
                p.copy_(b)
        weights, biases = extract_weights(net)
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(det)
    return TrainResult(
        weights=weights,
        biases=biases,
        input_norm=in_norm,
        output_norm=out_norm,
        split=split,
        rows=rows,
        best_epoch=int(best[1]),
        best_val_mse=float(best[0]),
        epochs_run=int(epoch),
        history={"train_mse_n2": hist_train, "val_mse_n2": hist_val},
        wall_time_s=time.perf_counter() - t0,
        torch_version=torch.__version__,
    )


def _output_text(robot_record: dict, m: int) -> str:
    """The model's output description: the tension order by name (the paper robot's as it always was)."""
    from pcr_core.tension_vector import TENSION_NAMES

    names = tuple(robot_record.get("describe", {}).get("tension_order", ()))
    if not names:
        return f"{m} tendon tensions, N, in the robot's tension order"
    if names == TENSION_NAMES:
        return "nine tendon tensions, N, order [leg0 t0..t2, leg1 t0..t2, leg2 t0..t2]"
    return f"{m} tendon tensions, N, order [{', '.join(names)}]"


def train_from_dataset(
    dataset, config: TrainConfig = TrainConfig(), out=None, progress=True, workspace_margin=None
):
    """Train on a loaded ``pcr_core.dataset.Dataset`` and (optionally) save the model to ``out``.

    The network's output size is the dataset robot's number of tensions (``config``'s architecture
    resized to it); the metadata records that robot (fingerprint, configuration, source file).
    Returns ``(TrainResult, metadata, model_path or None)``.
    """
    import dataclasses

    from pcr_core.dataset_file import content_summary
    from pcr_core.io import code_version
    from pcr_core.learning.model_file import save_model_file
    from pcr_core.learning.workspace import DEFAULT_MARGIN_M, TrainingDomain

    arr = dataset.arrays
    m = int(arr["tensions"].shape[1])
    config = dataclasses.replace(config, architecture=config.architecture.with_outputs(m))
    res = train_model(arr["positions"], arr["tensions"], arr["converged"], config, progress=progress)
    train_pos = arr["positions"][res.rows[res.split.train]]
    ws = TrainingDomain.fit(train_pos, DEFAULT_MARGIN_M if workspace_margin is None else workspace_margin)
    lo, hi = dataset.tension_bounds
    y = arr["tensions"][res.rows]
    baseline = float(np.mean((y[res.split.val] - y[res.split.train].mean(axis=0)) ** 2))
    meta = {
        "architecture": config.architecture.to_dict(),
        "architecture_text": config.architecture.describe(),
        "input": "platform position (x, y, z), m, base frame",
        "output": _output_text(dataset.metadata["robot"], m),
        "input_normalization": res.input_norm.to_dict(),
        "output_normalization": res.output_norm.to_dict(),
        "tension_bounds": {"lo": lo.tolist(), "hi": hi.tolist(), "unit": "N"},
        "output_policy": "clipped to tension_bounds",
        "workspace": ws.to_dict(),
        "workspace_policy": "targets outside the training-position convex hull + margin raise "
        "OutsideWorkspaceError unless outside='allow'",
        "robot": dataset.metadata["robot"],
        "dataset": {
            "path": str(dataset.path),
            "fingerprint": dataset.fingerprint,
            "content": content_summary(arr),
            "n_samples": dataset.n,
            "n_converged": int(res.rows.size),
            "n_nonconverged": int(dataset.n - res.rows.size),
            "seed": dataset.metadata["spec"]["seed"],
            "chunk_size": dataset.metadata["spec"]["chunk_size"],
            "mode": dataset.metadata["spec"]["mode"],
            "preset": dataset.metadata["spec"]["preset"],
        },
        "split": {
            "seed": config.seed,
            "fractions": list(config.fractions),
            "sizes": res.split.sizes(),
            "over": "converged rows in dataset order",
        },
        "training": {**config.to_dict(), **res.summary(), "history": res.history},
        "metrics": {
            "best_val_mse_n2": res.best_val_mse,
            "best_epoch": res.best_epoch,
            "val_mse_predict_mean_baseline_n2": baseline,
            "paper_val_mse": PAPER["val_mse_n2"],
            "paper_best_epoch": PAPER["best_epoch"],
        },
        "code_version": code_version(),
    }
    path = None
    if out is not None:
        path = save_model_file(out, res.weights, res.biases, ws.arrays(), meta)
    return res, meta, path
