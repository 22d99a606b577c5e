"""The torch network for an ``Architecture`` (imports torch: used by training only)."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from pcr_core.learning.architecture import Architecture

_TORCH_ACTIVATIONS = {
    "relu": nn.ReLU,
    "sigmoid": nn.Sigmoid,
    "tanh": nn.Tanh,
    "identity": nn.Identity,
}


def build_network(arch: Architecture) -> nn.Sequential:
    """``nn.Sequential`` of Linear + activation pairs; the last Linear has no activation.

    Parameters are float64 (the data are small; numpy inference then matches to ~1e-15).
    Initialisation: torch's default for ``nn.Linear`` under the current ``torch.manual_seed``.
    """
    sizes = arch.layer_sizes
    layers = []
    for i, act in enumerate(arch.layer_activations):
        layers.append(nn.Linear(sizes[i], sizes[i + 1], dtype=torch.float64))
        if act != "identity":
            layers.append(_TORCH_ACTIVATIONS[act]())
    return nn.Sequential(*layers)


def linear_layers(net: nn.Sequential) -> list:
    return [m for m in net if isinstance(m, nn.Linear)]


def extract_weights(net: nn.Sequential) -> tuple:
    """Copies of (weights [(out, in)], biases [(out,)]) as float64 numpy arrays."""
    lin = linear_layers(net)
    ws = [m.weight.detach().cpu().numpy().astype(np.float64).copy() for m in lin]
    bs = [m.bias.detach().cpu().numpy().astype(np.float64).copy() for m in lin]
    return ws, bs


def load_weights(net: nn.Sequential, weights, biases) -> None:
    with torch.no_grad():
        for m, w, b in zip(linear_layers(net), weights, biases):
            m.weight.copy_(torch.as_tensor(np.asarray(w), dtype=m.weight.dtype))
            m.bias.copy_(torch.as_tensor(np.asarray(b), dtype=m.bias.dtype))
