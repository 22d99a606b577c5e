"""Shipped model files. ``default/model.npz`` is the default inverse model, trained on the paper's
random-tension data (see docs/learning.md); ``wellposed/model.npz`` is the same architecture trained
on physics-inverse labels (``pcr generate --mode inverse``; see docs/inverse.md)."""

from pathlib import Path

#: Directory of the shipped default model.
DEFAULT_MODEL_DIR = Path(__file__).resolve().parent / "default"


def default_model_path() -> Path:
    return DEFAULT_MODEL_DIR / "model.npz"


#: Directory of the shipped well-posed model (least-effort physics-inverse labels).
WELLPOSED_MODEL_DIR = Path(__file__).resolve().parent / "wellposed"
