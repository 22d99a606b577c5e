"""The learning CLI end to end on small data: generate -> train -> evaluate; inverse; bench ann."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pcr_core import InverseModel
from pcr_core.cli.main import main

pytestmark = pytest.mark.process

REPO = Path(__file__).resolve().parent.parent
needs_torch = pytest.mark.skipif(
    importlib.util.find_spec("torch") is None, reason="training needs torch: pip install 'pcr_ros[train]'"
)
PNG = b"\x89PNG\r\n\x1a\n"


def _json(capsys):
    return json.loads(capsys.readouterr().out)


def test_cli_modules_and_inference_import_no_torch():
    code = (
        "import sys; from pcr_core.cli.main import build_parser; build_parser(); "
        "from pcr_core import InverseModel; InverseModel.load().predict([0.0, 0.0, 0.2968]); "
        "assert 'torch' not in sys.modules, 'torch imported'"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory):
    root = tmp_path_factory.mktemp("pipe")
    return {"data": root / "data", "model": root / "model", "eval": root / "eval", "plots": root / "plots"}


@needs_torch
def test_generate_train_evaluate_small(pipeline, capsys):
    d, m, e = pipeline["data"], pipeline["model"], pipeline["eval"]
    assert (
        main(
            [
                "generate",
                "--n",
                "240",
                "--seed",
                "1",
                "--out",
                str(d),
                "--chunk-size",
                "80",
                "--workers",
                "1",
                "--no-progress",
                "--json",
            ]
        )
        == 0
    )
    g = _json(capsys)
    assert g["n"] == 240 and g["n_chunks"] == 3 and g["n_converged"] + g["n_nonconverged"] == 240
    assert (
        main(
            [
                "train",
                str(d),
                "--out",
                str(m),
                "--epochs",
                "40",
                "--patience",
                "10",
                "--seed",
                "2",
                "--no-progress",
                "--json",
            ]
        )
        == 0
    )
    t = _json(capsys)
    assert 1 <= t["best_epoch"] <= t["epochs_run"] <= 40
    assert t["split_sizes"] == {"train": 168, "val": 36, "test": 36}
    assert t["best_val_mse_n2"] < t["val_mse_predict_mean_baseline_n2"]
    model = InverseModel.load(m)
    assert model.metadata["dataset"]["fingerprint"] == g["fingerprint"]
    assert model.metadata["training"]["best_epoch"] == t["best_epoch"]
    assert len(model.metadata["training"]["history"]["val_mse_n2"]) == t["epochs_run"]
    assert (m / "model.json").exists()
    assert (
        main(
            [
                "evaluate",
                "--model",
                str(m),
                "--data",
                str(d),
                "--fresh",
                "40",
                "--timing-samples",
                "10",
                "--batch",
                "20000",
                "--out",
                str(e),
                "--plots-out",
                str(pipeline["plots"]),
                "--no-progress",
                "--json",
            ]
        )
        == 0
    )
    r = _json(capsys)
    assert r["test_split"]["n_targets"] == 36 and r["fresh"]["n_targets"] <= 40
    for key in ("test_split", "fresh"):
        pos = r[key]["position"]
        assert 0 <= pos["median_mm"] <= pos["p95_mm"] <= pos["max_mm"]
        assert pos["mean_pct_leg"] == pytest.approx(pos["mean_mm"] / 300.0 * 100, rel=1e-9)
        assert r[key]["tension"]["mse_n2"] > 0
    tm = r["timing"]
    assert tm["n_samples"] >= 1 and tm["physics_solve_mean_s"] > 0 and tm["ann_inference_mean_s"] > 0
    assert (e / "report.json").exists() and "| test split |" in (e / "report.md").read_text()
    for name in ("loss_curves", "test_positions", "fresh_positions", "workspace", "position_error_hist"):
        assert (pipeline["plots"] / f"{name}.png").read_bytes()[:8] == PNG
    # dataset of another run is refused for the test split
    assert (
        main(
            [
                "generate",
                "--n",
                "30",
                "--seed",
                "9",
                "--out",
                str(d) + "_other",
                "--workers",
                "1",
                "--no-progress",
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert (
        main(
            [
                "evaluate",
                "--model",
                str(m),
                "--data",
                str(d) + "_other",
                "--no-plots",
                "--out",
                str(e),
                "--no-progress",
            ]
        )
        == 2
    )
    assert "not the one this model was trained on" in capsys.readouterr().err


@needs_torch
def test_train_other_architecture_by_flag(capsys, tmp_path):
    data = tmp_path / "d"
    assert (
        main(["generate", "--n", "60", "--seed", "4", "--out", str(data), "--workers", "1", "--no-progress"])
        == 0
    )
    assert (
        main(
            [
                "train",
                str(data),
                "--out",
                str(tmp_path / "m.npz"),
                "--hidden",
                "16,8",
                "--activations",
                "tanh,sigmoid",
                "--epochs",
                "3",
                "--no-progress",
                "--json",
            ]
        )
        == 0
    )
    capsys.readouterr()
    model = InverseModel.load(tmp_path / "m.npz")
    assert model.architecture.layer_sizes == (3, 16, 8, 9)
    assert model.architecture.activations == ("tanh", "sigmoid")
    assert (
        main(
            [
                "train",
                str(data),
                "--out",
                str(tmp_path / "x"),
                "--hidden",
                "16,8",
                "--activations",
                "relu",
                "--no-progress",
            ]
        )
        == 2
    )
    assert "activations" in capsys.readouterr().err


def test_inverse_command(capsys):
    model = InverseModel.load()
    c = 0.5 * (model.domain.lo + model.domain.hi)
    target = ",".join(f"{v:.6f}" for v in c)
    assert main(["inverse", "--target", target, "--json", "--check"]) == 0
    out = _json(capsys)
    t = np.asarray(out["tensions_n"])
    assert t.shape == (9,) and np.all(t >= 0) and np.all(t <= 20)
    np.testing.assert_allclose(t, model.predict(np.asarray(c).round(6)), atol=1e-12)
    assert out["converged"] and out["error_mm"] < 5.0 and out["in_workspace"]
    assert main(["inverse", "--target", target]) == 0
    assert "tensions (N):" in capsys.readouterr().out
    for bad in ("0,0", "a,b,c", "nan,0,0.3", "0,0,0.5"):
        assert main(["inverse", "--target", bad]) == 2
        assert "pcr: error:" in capsys.readouterr().err
    assert main(["inverse", "--target", "0,0,0.5", "--allow-outside", "--json"]) == 0
    assert _json(capsys)["in_workspace"] is False


def test_inverse_physics_modes(capsys):
    model = InverseModel.load()
    c = 0.5 * (model.domain.lo + model.domain.hi)
    target = ",".join(f"{v:.6f}" for v in c)
    for mode in ("physics", "ann+refine"):
        assert main(["inverse", "--target", target, "--mode", mode, "--json"]) == 0
        out = _json(capsys)
        assert out["mode"] == mode and out["reachable"] and out["error_mm"] < 1e-3


def test_bench_ann_small(capsys):
    assert main(["bench", "ann", "--single", "2000", "--batch", "20000", "--physics", "5", "--json"]) == 0
    res = _json(capsys)
    assert res["single_query"]["median_us"] > 0 and res["batch"]["queries_per_s"] > 0
    assert res["warm_physics"]["n_solves"] == 5 and res["speedup_vs_warm_physics"] > 0
    assert set(res["pass"]) == {"single_query", "speedup", "batch"}
    assert main(["bench", "ann", "--single", "500", "--batch", "2000", "--physics", "2"]) == 0
    assert "speed-up vs warm physics" in capsys.readouterr().out


@needs_torch
def test_train_no_better_than_the_mean_warns(capsys, tmp_path):
    """A network that has not learned (one epoch at a vanishing learning rate) is flagged."""
    data = tmp_path / "d"
    assert (
        main(["generate", "--n", "60", "--seed", "4", "--out", str(data), "--workers", "1", "--no-progress"])
        == 0
    )
    capsys.readouterr()
    assert (
        main(
            [
                "train",
                str(data),
                "--out",
                str(tmp_path / "m.npz"),
                "--epochs",
                "1",
                "--lr",
                "1e-12",
                "--no-progress",
                "--json",
            ]
        )
        == 0
    )
    captured = capsys.readouterr()
    t = json.loads(captured.out)
    assert t["best_val_mse_n2"] >= t["val_mse_predict_mean_baseline_n2"]
    assert "no better than predicting the mean" in captured.err
