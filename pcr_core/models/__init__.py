"""Shipped model files. ``default/model.npz`` is the default inverse model (see docs/learning.md)."""
from pathlib import Path

#: Directory of the shipped default model.
DEFAULT_MODEL_DIR = Path(__file__).resolve().parent / "default"


def default_model_path() -> Path:
    return DEFAULT_MODEL_DIR / "model.npz"
