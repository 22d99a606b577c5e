"""The shipped default model is re-validated against the physics on freshly simulated samples."""

import numpy as np
import pytest

from pcr_core import InverseModel, ParallelRobot
from pcr_core.learning.evaluation import evaluate_targets, fresh_samples

#: Documented accuracy of the shipped default (docs/learning.md), re-checked on fresh in-workspace
#: targets: distance (mm) between the target and the platform position reached when the predicted
#: tensions are re-simulated.
DEFAULT_MODEL_POSITION_BOUND_MM = {"median": 0.6, "p95": 2.5}


@pytest.fixture(scope="module")
def robot():
    return ParallelRobot.from_preset("accurate")


def test_shipped_model_is_for_the_default_robot(robot):
    model = InverseModel.load(robot=robot)  # raises ModelMismatchError otherwise
    assert model.robot_fingerprint == robot.fingerprint()
    lo, hi = robot.tension_bounds
    np.testing.assert_array_equal(model.tension_bounds[0], lo)
    np.testing.assert_array_equal(model.tension_bounds[1], hi)


def test_shipped_model_meets_its_documented_position_bound_on_fresh_samples(robot):
    model = InverseModel.load(robot=robot)
    # seed never used by the training pipeline (dataset seed 0 -> chunk seeds; report seed 12345)
    tensions, targets, n_failed = fresh_samples(robot, 300, seed=2027)
    assert n_failed == 0
    inside = model.in_workspace(targets)
    assert inside.mean() > 0.95  # fresh targets from the training distribution lie in the workspace
    res, arr = evaluate_targets(model, robot, targets[inside], tensions[inside])
    assert res["n_resim_nonconverged"] == 0
    pos = res["position"]
    assert pos["median_mm"] <= DEFAULT_MODEL_POSITION_BOUND_MM["median"], pos
    assert pos["p95_mm"] <= DEFAULT_MODEL_POSITION_BOUND_MM["p95"], pos
    # tensions: better than predicting the mean tension, and always within the bounds
    baseline = np.mean((tensions - model.metadata["output_normalization"]["offset"]) ** 2)
    assert res["tension"]["mse_n2"] < baseline
    lo, hi = robot.tension_bounds
    assert np.all(arr["pred"] >= lo) and np.all(arr["pred"] <= hi)
