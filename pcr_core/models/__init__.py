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
#: Its documented accuracy (docs/inverse.md), re-checked by tests/test_wellposed_model.py: distance
#: (mm) from the target after re-simulating the predicted tensions, fresh reachable targets.
WELLPOSED_MODEL_POSITION_BOUND_MM = {"median": 0.3, "p95": 1.0}

#: Documented accuracy of the shipped default (docs/learning.md), re-checked by
#: tests/test_inverse_model_shipped.py on fresh in-workspace targets: distance (mm) between the
#: target and the platform position reached when the predicted tensions are re-simulated.
DEFAULT_MODEL_POSITION_BOUND_MM = {"median": 0.6, "p95": 2.5}
