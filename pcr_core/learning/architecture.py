"""Network architecture: fully connected layers and where each activation sits.

The paper (Sec. II-B) uses input (x, y, z) -> hidden 40, 30, 20, 9 -> 9 outputs, "a combination of
ReLU and Sigmoid". Our default (``PAPER_ARCHITECTURE``), stated exactly:

====================  =======  ==========
layer                 neurons  activation
====================  =======  ==========
input (x, y, z)       3        (normalised, see ``normalization``)
hidden 1              40       ReLU
hidden 2              30       ReLU
hidden 3              20       ReLU
hidden 4              9        Sigmoid
output (tensions)     9        linear (identity), then de-normalised to N
====================  =======  ==========

Other architectures are a flag: ``pcr train --hidden 64,64 --activations tanh,tanh``. The output size is
the robot's number of tensions (``pcr train`` takes it from the dataset; nine for the paper robot).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcr_core.errors import PCRInputError
from pcr_core.tension_vector import N_TENSIONS

#: Activations known to both the torch network and the numpy forward pass.
ACTIVATIONS = ("relu", "sigmoid", "tanh", "identity")


@dataclass(frozen=True)
class Architecture:
    """Fully connected net: ``n_inputs -> hidden[0] -> ... -> hidden[-1] -> n_outputs`` (linear out).

    ``activations[i]`` is applied after hidden layer ``i``; the output layer is always linear.
    """

    hidden: tuple = (40, 30, 20, 9)
    activations: tuple = ("relu", "relu", "relu", "sigmoid")
    n_inputs: int = 3
    n_outputs: int = N_TENSIONS

    def __post_init__(self):
        hidden = tuple(int(h) for h in self.hidden)
        acts = tuple(str(a).strip().lower() for a in self.activations)
        object.__setattr__(self, "hidden", hidden)
        object.__setattr__(self, "activations", acts)
        if len(hidden) == 0:
            raise PCRInputError("architecture needs at least one hidden layer")
        if any(h < 1 for h in hidden):
            raise PCRInputError(f"hidden layer sizes must be >= 1, got {hidden}")
        if len(acts) != len(hidden):
            raise PCRInputError(f"{len(hidden)} hidden layers but {len(acts)} activations ({','.join(acts)})")
        bad = [a for a in acts if a not in ACTIVATIONS]
        if bad:
            raise PCRInputError(f"unknown activation(s) {bad}; choose from {ACTIVATIONS}")
        if self.n_inputs < 1 or self.n_outputs < 1:
            raise PCRInputError("n_inputs and n_outputs must be >= 1")

    def with_outputs(self, n_outputs: int) -> "Architecture":
        """This architecture with ``n_outputs`` outputs (the robot's number of tensions)."""
        if int(n_outputs) == self.n_outputs:
            return self
        return Architecture(self.hidden, self.activations, self.n_inputs, int(n_outputs))

    @property
    def layer_sizes(self) -> tuple:
        """All widths, input to output, e.g. (3, 40, 30, 20, 9, 9)."""
        return (self.n_inputs, *self.hidden, self.n_outputs)

    @property
    def layer_activations(self) -> tuple:
        """Activation after each affine layer (the last one is 'identity')."""
        return (*self.activations, "identity")

    @property
    def n_parameters(self) -> int:
        s = self.layer_sizes
        return int(sum(s[i] * s[i + 1] + s[i + 1] for i in range(len(s) - 1)))

    def to_dict(self) -> dict:
        return {
            "n_inputs": self.n_inputs,
            "hidden": list(self.hidden),
            "activations": list(self.activations),
            "n_outputs": self.n_outputs,
            "output_activation": "identity",
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Architecture":
        try:
            return cls(
                hidden=tuple(d["hidden"]),
                activations=tuple(d["activations"]),
                n_inputs=int(d.get("n_inputs", 3)),
                n_outputs=int(d.get("n_outputs", N_TENSIONS)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, PCRInputError):
                raise
            raise PCRInputError(f"invalid architecture record {d!r}: {exc}") from None

    @classmethod
    def parse(cls, hidden: str, activations: str | None = None) -> "Architecture":
        """From CLI strings: ``'40,30,20,9'`` and ``'relu,relu,relu,sigmoid'``.

        Without ``activations``: the paper's rule, ReLU everywhere and Sigmoid on the last hidden layer.
        """
        try:
            sizes = tuple(int(s) for s in str(hidden).split(",") if s.strip())
        except ValueError:
            raise PCRInputError(f"--hidden must be comma-separated integers, got {hidden!r}") from None
        if activations is None or not str(activations).strip():
            acts = ("relu",) * (len(sizes) - 1) + ("sigmoid",) if sizes else ()
        else:
            acts = tuple(a for a in str(activations).split(",") if a.strip())
        return cls(hidden=sizes, activations=acts)

    def describe(self) -> str:
        """Human-readable one-liner: ``3 -> 40 relu -> 30 relu -> 20 relu -> 9 sigmoid -> 9 linear``."""
        parts = [str(self.n_inputs)]
        parts += [f"{h} {a}" for h, a in zip(self.hidden, self.activations)]
        parts.append(f"{self.n_outputs} linear")
        return " -> ".join(parts)


PAPER_ARCHITECTURE = Architecture()


def _sigmoid(z: np.ndarray) -> np.ndarray:
    # numerically safe: exp of a non-positive argument only
    out = np.exp(-np.abs(z))
    pos = z >= 0
    return np.where(pos, 1.0 / (1.0 + out), out / (1.0 + out))


def apply_activation(name: str, z: np.ndarray) -> np.ndarray:
    """Activation on a numpy array (new array)."""
    if name == "relu":
        return np.maximum(z, 0.0)
    if name == "sigmoid":
        return _sigmoid(z)
    if name == "tanh":
        return np.tanh(z)
    if name == "identity":
        return z
    raise PCRInputError(f"unknown activation {name!r}")


def forward_numpy(weights, biases, activations, x: np.ndarray) -> np.ndarray:
    """Reference numpy forward pass. ``weights[i]`` has shape (out, in) as in torch ``nn.Linear``.

    ``x``: (N, n_in) -> (N, n_out). Same maths as the torch network (checked in tests).
    """
    h = np.asarray(x, dtype=np.float64)
    for w, b, act in zip(weights, biases, activations):
        h = apply_activation(act, h @ w.T + b)
    return h
