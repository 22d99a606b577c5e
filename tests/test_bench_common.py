"""pcr_core.bench.common (the shared statistics and output helpers), pcr_core.machine (the machine
record) and pcr_core.paper (the paper's reference numbers)."""

import json

import numpy as np
import pytest

from pcr_core import machine, paper
from pcr_core.bench import common


def test_timing_stats_values_units_and_scale():
    v = np.arange(1.0, 101.0)  # 1 .. 100 s
    s = common.timing_stats(v, scale=1e3, unit="ms", keys=common.STAT_KEYS, ddof=1)
    assert s["n"] == 100
    assert s["mean_ms"] == pytest.approx(50500.0)
    assert s["median_ms"] == pytest.approx(50500.0)
    assert s["p95_ms"] == pytest.approx(np.percentile(v, 95) * 1e3)
    assert s["p99_ms"] == pytest.approx(np.percentile(v, 99) * 1e3)
    assert s["min_ms"] == 1e3 and s["max_ms"] == 1e5
    assert s["std_ms"] == pytest.approx(np.std(v, ddof=1) * 1e3)
    assert set(common.timing_stats(v)) == {"mean", "median", "p95", "max"}


def test_timing_stats_empty_and_single_and_bad_key():
    e = common.timing_stats([], unit="ms", keys=("n", "median", "p99"))
    assert e == {"n": 0, "median_ms": None, "p99_ms": None}
    assert common.timing_stats([2.0], keys=("std",), ddof=1) == {"std": 0.0}
    with pytest.raises(ValueError):
        common.timing_stats([1.0], keys=("p50",))


def test_machine_info_has_load_and_line_reports_it():
    m = machine.machine_info()
    assert m["cpu_count"] >= 1 and m["python"]
    assert m["loadavg"] is None or len(m["loadavg"]) == 3
    line = machine.load_line(m)
    assert "CPUs" in line and ("load average" in line)
    no_load = machine.load_line({"cpu_count": 2, "loadavg": None})
    assert no_load == "machine: 2 CPUs (load average not available)"
    assert "load average 1.25" in machine.load_line({"cpu_count": 2, "loadavg": (1.25, 1.0, 0.5)})


def test_emit_json_table_and_file(tmp_path, capsys):
    res = {"a": np.float64(1.5), "b": np.arange(3), "c": [np.int64(2)]}
    out = tmp_path / "sub" / "r.json"
    common.emit(res, "TABLE", as_json=False, out=out)
    assert capsys.readouterr().out == "TABLE\n"
    assert json.loads(out.read_text()) == {"a": 1.5, "b": [0, 1, 2], "c": [2]}
    common.emit(res, "TABLE", as_json=True)
    assert json.loads(capsys.readouterr().out)["a"] == 1.5


def test_format_rows_and_check():
    text = common.format_rows([("x", "1"), ("long name", "22")], head=("metric", "value"))
    lines = text.splitlines()
    assert lines[0].startswith("metric") and set(lines[1].replace(" ", "")) == {"-"}
    assert lines[3].startswith("long name  22")
    assert common.check(1.0, 2.0, "max") and not common.check(3.0, 2.0, "max")
    assert common.check(3.0, 2.0, "min") and not common.check(None, 2.0)


def test_paper_reference_numbers_are_the_papers():
    assert paper.PAPER_SOLVE_S == {"mean": 0.256, "std": 0.470}
    assert paper.PAPER["ann_query_s"] == {"mean": 0.014, "std": 0.007}
    assert paper.PAPER["speedup"] == pytest.approx(0.256 / 0.014, rel=0.02)
    assert paper.paper_timing_record() == {
        "physics_mean_s": 0.256,
        "physics_std_s": 0.470,
        "ann_mean_s": 0.014,
        "ann_std_s": 0.007,
    }
