"""Shipped model files. ``default/model.npz`` is the default inverse model (see docs/learning.md)."""
from pathlib import Path

#: Directory of the shipped default model.
DEFAULT_MODEL_DIR = Path(__file__).resolve().parent / "default"


def default_model_path() -> Path:
    return DEFAULT_MODEL_DIR / "model.npz"

#: Documented accuracy of the shipped default (docs/learning.md), re-checked by
#: tests/test_inverse_model_shipped.py on fresh in-workspace targets: distance (mm) between the
#: target and the platform position reached when the predicted tensions are re-simulated.
DEFAULT_MODEL_POSITION_BOUND_MM = {"median": 0.6, "p95": 2.5}
