"""The shipped well-posed ANN (trained on physics-inverse labels) re-validated against the physics."""

import numpy as np
import pytest

from pcr_core import InverseModel, ParallelRobot
from pcr_core.models import WELLPOSED_MODEL_DIR
from pcr_core.tension_vector import resimulated_error
from pcr_core.workspace import load_default_workspace

#: Documented accuracy of the well-posed model (docs/inverse.md): distance (mm) from the target after
#: re-simulating the predicted tensions, fresh reachable targets.
WELLPOSED_MODEL_POSITION_BOUND_MM = {"median": 0.3, "p95": 1.0}


def fresh_targets(robot, workspace, n, seed):
    """n seeded targets uniform in the reachable workspace, 0.5 mm inside its hull (as the inverse
    benchmark draws them)."""
    return workspace.sample(n, np.random.default_rng(seed), margin=-5e-4)


@pytest.fixture(scope="module")
def robot():
    return ParallelRobot.from_preset("accurate")


def test_wellposed_model_matches_robot_and_was_trained_on_inverse_labels(robot):
    model = InverseModel.load(WELLPOSED_MODEL_DIR, robot=robot)  # fingerprint checked
    assert model.metadata["dataset"]["mode"] == "inverse"


def test_wellposed_model_reaches_fresh_targets(robot):
    """Fresh targets (never seen, seeded), confirmed reachable by the physics inverse."""
    model = InverseModel.load(WELLPOSED_MODEL_DIR, robot=robot)
    targets = fresh_targets(robot, load_default_workspace(robot), 80, seed=123)
    reachable = np.array([robot.inverse(p).reachable for p in targets])
    targets = targets[reachable]
    assert len(targets) >= 70
    err_mm = resimulated_error(robot, targets, model.predict(targets, outside="allow")) * 1e3
    assert np.median(err_mm) <= WELLPOSED_MODEL_POSITION_BOUND_MM["median"]
    assert np.percentile(err_mm, 95) <= WELLPOSED_MODEL_POSITION_BOUND_MM["p95"]


def test_wellposed_beats_paper_model_on_the_same_targets(robot):
    paper = InverseModel.load(None, robot=robot)
    wellposed = InverseModel.load(WELLPOSED_MODEL_DIR, robot=robot)
    targets = fresh_targets(robot, load_default_workspace(robot), 60, seed=7)
    e_paper = resimulated_error(robot, targets, paper.predict(targets, outside="allow"))
    e_well = resimulated_error(robot, targets, wellposed.predict(targets, outside="allow"))
    assert np.median(e_well) < 0.5 * np.median(e_paper)


def test_ann_refine_is_exact(robot):
    model = InverseModel.load(WELLPOSED_MODEL_DIR, robot=robot)
    targets = fresh_targets(robot, load_default_workspace(robot), 5, seed=9)
    for p in targets:
        res = robot.inverse(p, guess=model.predict(p, outside="allow"))
        if res.reachable:
            assert np.linalg.norm(robot.solve(res.tensions).position - p) < 1e-8
