"""Network definition, normalisation, split and the training loop (no physics needed here)."""

import numpy as np
import pytest
import torch

from pcr_core.errors import PCRInputError
from pcr_core.learning.architecture import PAPER_ARCHITECTURE, Architecture, forward_numpy
from pcr_core.learning.kernels import pack, predict_one
from pcr_core.learning.network import build_network, extract_weights, load_weights
from pcr_core.learning.normalization import Normalization
from pcr_core.learning.split import parse_fractions, split_indices
from pcr_core.learning.training import TrainConfig, train_model


def test_paper_architecture_is_3_40_30_20_9_9_with_documented_activations():
    a = PAPER_ARCHITECTURE
    assert a.layer_sizes == (3, 40, 30, 20, 9, 9)
    assert a.activations == ("relu", "relu", "relu", "sigmoid")
    assert a.layer_activations[-1] == "identity"
    net = build_network(a)
    kinds = [type(m).__name__ for m in net]
    assert kinds == ["Linear", "ReLU", "Linear", "ReLU", "Linear", "ReLU", "Linear", "Sigmoid", "Linear"]
    assert sum(p.numel() for p in net.parameters()) == a.n_parameters
    assert Architecture.from_dict(a.to_dict()) == a


def test_architecture_flags_and_errors():
    a = Architecture.parse("64,32", "tanh,relu")
    assert a.layer_sizes == (3, 64, 32, 9) and a.activations == ("tanh", "relu")
    assert Architecture.parse("40,30,20,9").activations == PAPER_ARCHITECTURE.activations
    for hidden, acts in [
        ("40,30", "relu"),
        ("40,x", None),
        ("", None),
        ("40", "swish"),
        ("0,3", "relu,relu"),
    ]:
        with pytest.raises(PCRInputError):
            Architecture.parse(hidden, acts)


@pytest.mark.parametrize(
    "acts", [("relu", "relu", "relu", "sigmoid"), ("tanh", "sigmoid", "identity", "relu")]
)
def test_numpy_and_compiled_forward_equal_torch(acts):
    torch.manual_seed(3)
    arch = Architecture(hidden=(40, 30, 20, 9), activations=acts)
    net = build_network(arch)
    x = np.random.default_rng(0).normal(size=(257, 3)) * 3
    with torch.no_grad():
        ref = net(torch.as_tensor(x)).numpy()
    ws, bs = extract_weights(net)
    np.testing.assert_allclose(forward_numpy(ws, bs, arch.layer_activations, x), ref, rtol=0, atol=1e-12)
    # compiled single-query kernel, with a hull that contains everything and wide bounds
    normals = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    p, meta = pack(
        ws, bs, arch.layer_activations, normals, -np.full(6, 100.0), np.full(9, -1e9), np.full(9, 1e9)
    )
    out = np.empty(9)
    for i in range(0, 257, 16):
        assert predict_one(x[i], p, meta, out) <= 0
        np.testing.assert_allclose(out, ref[i], rtol=0, atol=1e-12)
    # round trip of weights into a fresh network
    net2 = build_network(arch)
    load_weights(net2, ws, bs)
    with torch.no_grad():
        np.testing.assert_array_equal(net2(torch.as_tensor(x)).numpy(), ref)


def test_normalization_fit_roundtrip_and_constant_column():
    data = np.column_stack([np.linspace(0, 1, 50), np.full(50, 7.0), np.linspace(-3, 9, 50)])
    n = Normalization.fit(data)
    z = n.normalize(data)
    np.testing.assert_allclose(z[:, [0, 2]].mean(0), 0, atol=1e-12)
    np.testing.assert_allclose(z[:, [0, 2]].std(0), 1, atol=1e-12)
    assert n.scale[1] == 1.0 and np.all(z[:, 1] == 0)
    np.testing.assert_allclose(n.denormalize(z), data, atol=1e-12)
    assert Normalization.from_dict(n.to_dict()).scale.tolist() == n.scale.tolist()
    with pytest.raises(PCRInputError):
        Normalization([0.0, 0.0], [1.0, 0.0])


def test_split_is_70_15_15_disjoint_complete_and_seeded():
    s = split_indices(2000, seed=0)
    assert s.sizes() == {"train": 1400, "val": 300, "test": 300}
    allidx = np.concatenate([s.train, s.val, s.test])
    assert np.array_equal(np.sort(allidx), np.arange(2000))
    s2 = split_indices(2000, seed=0)
    assert all(np.array_equal(a, b) for a, b in zip((s.train, s.val, s.test), (s2.train, s2.val, s2.test)))
    assert not np.array_equal(split_indices(2000, seed=1).test, s.test)
    small = split_indices(7, 0)
    assert min(small.sizes().values()) >= 1 and sum(small.sizes().values()) == 7
    with pytest.raises(PCRInputError):
        parse_fractions("0.5,0.5,0.5")
    with pytest.raises(PCRInputError):
        split_indices(2, 0)


def _synthetic(n=400, seed=0):
    """A smooth 3 -> 9 map (not the robot): enough to exercise the training loop."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, (n, 3))
    y = 10 + 5 * np.tanh(x @ rng.normal(size=(3, 9)))
    return x, y, np.ones(n, bool)


def test_training_is_deterministic_and_early_stopping_keeps_the_best_epoch():
    x, y, c = _synthetic()
    cfg = TrainConfig(seed=5, max_epochs=60, patience=8, batch_size=32, learning_rate=3e-3)
    a = train_model(x, y, c, cfg, progress=False)
    b = train_model(x, y, c, cfg, progress=False)
    for wa, wb in zip(a.weights + a.biases, b.weights + b.biases):
        np.testing.assert_array_equal(wa, wb)
    val = np.asarray(a.history["val_mse_n2"])
    assert a.best_epoch == int(np.argmin(val)) + 1
    assert a.best_val_mse == pytest.approx(val.min())
    assert a.epochs_run == val.size and (a.epochs_run == 60 or a.epochs_run - a.best_epoch == 8)
    # the kept weights are those of the best epoch: re-evaluate the validation MSE in physical units
    xv, yv = x[a.split.val], y[a.split.val]
    pred = a.output_norm.denormalize(
        forward_numpy(a.weights, a.biases, PAPER_ARCHITECTURE.layer_activations, a.input_norm.normalize(xv))
    )
    assert np.mean((pred - yv) ** 2) == pytest.approx(a.best_val_mse, rel=1e-9)
    assert a.best_val_mse < np.mean((yv - y[a.split.train].mean(0)) ** 2)  # it learned something
    c2 = train_model(x, y, c, TrainConfig(seed=6, max_epochs=3), progress=False)
    assert not np.array_equal(c2.weights[0], a.weights[0])


def test_training_uses_converged_rows_only_and_rejects_bad_input():
    x, y, c = _synthetic(200)
    c[::4] = False
    x_bad = x.copy()
    x_bad[::4] = np.nan  # non-converged rows may hold anything; they are never used
    r = train_model(x_bad, y, c, TrainConfig(max_epochs=2), progress=False)
    assert r.rows.size == 150 and not np.isin(np.arange(0, 200, 4), r.rows).any()
    with pytest.raises(PCRInputError):
        train_model(x[:, :2], y, c, TrainConfig(max_epochs=1), progress=False)
    with pytest.raises(PCRInputError):
        train_model(x, y, np.zeros(200, bool), TrainConfig(max_epochs=1), progress=False)
    with pytest.raises(PCRInputError):
        TrainConfig(learning_rate=-1)
