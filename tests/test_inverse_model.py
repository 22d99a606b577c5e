"""InverseModel on the real shipped model file: shapes, paths that must agree, policies, bad input."""

import shutil
import threading
import zipfile

import numpy as np
import pytest
import torch

from pcr_core import InverseModel, ParallelRobot, RobotConfig
from pcr_core.errors import PCRInputError
from pcr_core.learning.architecture import Architecture
from pcr_core.learning.model import ModelMismatchError, OutsideWorkspaceError, default_model_path
from pcr_core.learning.network import build_network, load_weights


@pytest.fixture(scope="module")
def model():
    return InverseModel.load()


@pytest.fixture(scope="module")
def targets(model):
    """Targets spread over the training workspace (the training-split positions of the hull box)."""
    ws = model.domain
    rng = np.random.default_rng(11)
    centre = 0.5 * (ws.lo + ws.hi)
    x = centre + 0.5 * (ws.hi - ws.lo) * (rng.random((4000, 3)) - 0.5)
    return x[model.in_workspace(x)][:500]


def test_default_model_loads_with_its_metadata(model):
    assert model.path == str(default_model_path())
    assert model.architecture == Architecture()
    meta = model.metadata
    for key in (
        "architecture",
        "input_normalization",
        "output_normalization",
        "tension_bounds",
        "robot",
        "dataset",
        "split",
        "training",
        "metrics",
        "workspace",
        "code_version",
    ):
        assert key in meta
    assert meta["robot"]["fingerprint"] == model.robot_fingerprint and len(model.robot_fingerprint) == 64
    assert meta["training"]["best_epoch"] >= 1 and meta["metrics"]["best_val_mse_n2"] > 0


def test_shapes_and_all_inference_paths_agree(model, targets):
    assert targets.shape[0] > 100
    batch = model.predict(targets)
    assert batch.shape == (targets.shape[0], 9)
    ref = model.predict_reference(targets)
    np.testing.assert_allclose(batch, ref, rtol=0, atol=1e-10)
    for x, yb in zip(targets[:50], batch[:50]):
        y = model.predict(x)
        assert y.shape == (9,)
        np.testing.assert_allclose(y, yb, rtol=0, atol=1e-10)
        np.testing.assert_allclose(model.predict(x.tolist()), y, rtol=0, atol=0)
    y, info = model.predict(targets[0], return_info=True)
    assert info["in_workspace"] is True and isinstance(info["clipped"], bool)
    assert model.predict(np.zeros((0, 3))).shape == (0, 9)


def test_numpy_inference_equals_the_torch_network(model, targets):
    net = build_network(model.architecture)
    load_weights(net, model.weights, model.biases)
    z = model.input_norm.normalize(targets)
    with torch.no_grad():
        out = net(torch.as_tensor(z)).numpy()
    ref = np.clip(model.output_norm.denormalize(out), *model.tension_bounds)
    np.testing.assert_allclose(model.predict(targets), ref, rtol=0, atol=1e-10)


def test_outputs_are_clipped_to_the_tension_bounds(model):
    lo, hi = model.tension_bounds
    ws = model.domain
    # probe the whole hull box, extrapolation included, to reach the clip
    g = np.stack(np.meshgrid(*[np.linspace(a - 0.01, b + 0.01, 25) for a, b in zip(ws.lo, ws.hi)]), -1)
    x = g.reshape(-1, 3)
    y, info = model.predict(x, return_info=True, outside="allow")
    assert np.all(y >= lo) and np.all(y <= hi)
    raw = model.output_norm.denormalize(
        __import__("pcr_core.learning.architecture", fromlist=["x"]).forward_numpy(
            model.weights, model.biases, model.architecture.layer_activations, model.input_norm.normalize(x)
        )
    )
    clipped = ((raw < lo) | (raw > hi)).any(axis=1)
    np.testing.assert_array_equal(info["clipped"], clipped)


def test_targets_outside_the_training_workspace_are_refused_or_flagged(model):
    ws = model.domain
    centre = 0.5 * (ws.lo + ws.hi)
    far = centre + np.array([0.0, 0.0, 0.02])  # 2 cm above the workspace
    assert model.in_workspace(centre) is True and model.in_workspace(far) is False
    with pytest.raises(OutsideWorkspaceError, match="outside the training workspace"):
        model.predict(far)
    with pytest.raises(OutsideWorkspaceError, match="1 target"):
        model.predict(np.stack([centre, far]))
    y, info = model.predict(np.stack([centre, far]), return_info=True, outside="allow")
    assert info["in_workspace"].tolist() == [True, False] and y.shape == (2, 9)
    assert isinstance(OutsideWorkspaceError("x"), PCRInputError)
    # just beyond the margin is outside, just within it inside
    dist = ws.normals @ centre + ws.offsets + ws.margin  # < 0 inside the hull proper
    k = int(np.argmax(dist))  # nearest facet: the projection onto it lies on the hull
    normal = ws.normals[k]
    on_face = centre - dist[k] * normal
    assert model.in_workspace(on_face + 0.9 * ws.margin * normal)
    assert not model.in_workspace(on_face + 1.1 * ws.margin * normal)


@pytest.mark.parametrize(
    "bad",
    [
        [np.nan, 0, 0.297],
        [0, np.inf, 0.297],
        [0, 0, -np.inf],
        [0, 0],
        [0, 0, 0.3, 1],
        "0,0,0.3",
        None,
        [[0, 0, 0.297, 1]],
        np.zeros((2, 2, 3)),
        [["a", "b", "c"]],
    ],
)
def test_bad_targets_raise_a_clear_error(model, bad):
    with pytest.raises(PCRInputError):
        model.predict(bad)
    with pytest.raises(PCRInputError):
        model.predict(bad, return_info=True, outside="allow")


def test_batch_with_a_nan_row_names_the_row(model, targets):
    x = targets[:5].copy()
    x[3, 1] = np.nan
    with pytest.raises(PCRInputError, match="row 3"):
        model.predict(x)
    with pytest.raises(PCRInputError):
        model.predict(targets[:2], outside="maybe")


def test_thread_safe_single_queries(model, targets):
    expected = model.predict(targets[:64])
    errors = []

    def worker(k):
        for _ in range(20):
            for i in range(k, 64, 4):
                if not np.allclose(model.predict(targets[i]), expected[i], atol=1e-10):
                    errors.append(i)

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors


def test_robot_fingerprint_mismatch_is_a_clear_error(model):
    other = ParallelRobot(RobotConfig(youngs_modulus=2e6))
    with pytest.raises(ModelMismatchError, match="fingerprint"):
        InverseModel.load(robot=other)
    with pytest.raises(ModelMismatchError):
        model.check_robot(other)
    assert model.make_robot().fingerprint() == model.robot_fingerprint


def test_corrupt_truncated_or_foreign_model_files_raise_pcr_input_error(tmp_path):
    src = default_model_path()
    data = src.read_bytes()
    cases = {
        "truncated.npz": data[: len(data) // 2],
        "empty.npz": b"",
        "garbage.npz": b"not a zip file at all" * 10,
    }
    flipped = bytearray(data)
    flipped[len(flipped) // 3] ^= 0xFF  # inside a weight array: zip CRC or our checksum must catch it
    cases["flipped.npz"] = bytes(flipped)
    for name, blob in cases.items():
        (tmp_path / name).write_bytes(blob)
        with pytest.raises(PCRInputError):
            InverseModel.load(tmp_path / name)
    # a valid zip whose weights were altered (CRC recomputed): only our checksum can tell
    altered = tmp_path / "altered.npz"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(altered, "w") as zout:
        for item in zin.infolist():
            blob = zin.read(item.filename)
            if item.filename == "W1.npy":
                blob = blob[:-8] + np.float64(123.0).tobytes()
            zout.writestr(item, blob)
    with pytest.raises(PCRInputError, match="checksum"):
        InverseModel.load(altered)
    # a plain npz that is not a model
    np.savez(tmp_path / "foreign.npz", a=np.zeros(3))
    with pytest.raises(PCRInputError, match="not a pcr inverse model"):
        InverseModel.load(tmp_path / "foreign.npz")
    with pytest.raises(PCRInputError, match="does not exist"):
        InverseModel.load(tmp_path / "missing.npz")
    # the directory form and a copy elsewhere load
    shutil.copy(src, tmp_path / "model.npz")
    assert InverseModel.load(tmp_path).robot_fingerprint == InverseModel.load(src).robot_fingerprint


def test_views_read_only_and_float32_targets_take_the_same_answer(model):
    c = 0.5 * (model.domain.lo + model.domain.hi)
    ref = model.predict(c.copy())
    strided = np.column_stack([c, np.ones(3), np.ones(3)])[:, 0]  # non-contiguous view
    ro = c.copy()
    ro.flags.writeable = False
    for x in (strided, ro, list(c), tuple(c)):
        np.testing.assert_allclose(model.predict(x), ref, rtol=0, atol=1e-12)
    c32 = c.astype(np.float32)  # a (slightly) different target
    np.testing.assert_allclose(model.predict(c32), model.predict(c32.astype(np.float64)), rtol=0, atol=1e-12)


def test_one_workspace_vocabulary(model):
    """The reachable set is ReachableWorkspace, the model's input domain TrainingDomain: the old
    shared name ``Workspace`` (and ``InverseModel.workspace``) no longer exists to be confused."""
    import pcr_core.learning.workspace as training
    import pcr_core.strain_basis as strain_basis
    import pcr_core.workspace as reachable

    assert isinstance(model.domain, training.TrainingDomain) and not hasattr(model, "workspace")
    assert not hasattr(training, "Workspace") and not hasattr(reachable, "Workspace")
    assert not hasattr(strain_basis, "MODES")
