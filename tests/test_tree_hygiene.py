"""The committed tree carries no machine paths and no measured timings in Python comments.

A path like the one of a developer's checkout or scratch folder means nothing on a user's machine
(tests and scripts get temporary folders from :mod:`tempfile`), and a timing written into a comment
goes stale with the next change: measurements live in the benchmarks (``pcr bench ...``) and
docs/benchmarks.md. The two detectors are unit-tested on examples; the scans of the tracked files
run ``git ls-files`` (hence the ``process`` marker).
"""

from __future__ import annotations

import io
import re
import subprocess
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: an absolute path into a machine's own folders (a relative ``out/tmp/`` is fine)
MACHINE_PATH = re.compile(r"(?<![\w.~-])/(?:work|root|tmp|home)/")

_NUM = r"\d+(?:\.\d+)?(?:\s?(?:-|\.\.)\s?\d+(?:\.\d+)?)?"
#: a time figure: a number (or a range) and a time unit
_FIG = rf"{_NUM}\s?(?:ns|us|µs|ms|s)\b"
#: a time figure said to be measured: approximate, a cost, a statistic, a before -> after, a rate
MEASURED_TIMING = re.compile(
    rf"~\s?{_FIG}"
    rf"|\b(?:about|around|roughly|approx\.?|approximately|takes?|took|costs?|spends?|median|mean|p9[059])"
    rf"\s+(?:of\s+)?{_FIG}"
    rf"|\bmeasured\b[^.;]*?{_FIG}"
    rf"|{_NUM}\s?(?:ns|us|µs|ms|s)?\s?->\s?{_FIG}"
    rf"|{_FIG}\s+(?:per|a|each)\s+(?:call|query|solve|wake|step|iteration|evaluation|sample|publication)\b",
    re.IGNORECASE,
)


def comments_and_docstrings(source: str):
    """(line, text) of every comment line and docstring line (a string standing as a statement)."""
    tokens = tokenize.generate_tokens(io.StringIO(source).readline)
    previous = tokenize.NEWLINE
    for tok in tokens:
        if tok.type == tokenize.COMMENT:
            yield tok.start[0], tok.string
        elif tok.type == tokenize.STRING and previous in (tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT):
            for k, line in enumerate(tok.string.splitlines()):
                yield tok.start[0] + k, line
        if tok.type not in (tokenize.NL, tokenize.COMMENT):
            previous = tok.type


def measured_timings(source: str) -> list[tuple[int, str]]:
    """Comment and docstring lines of a Python source that state a measured timing."""
    return [(n, t.strip()) for n, t in comments_and_docstrings(source) if MEASURED_TIMING.search(t)]


def machine_paths(text: str) -> list[tuple[int, str]]:
    """Lines of a text that name an absolute path into a machine's own folders."""
    return [(n, line.strip()) for n, line in enumerate(text.splitlines(), 1) if MACHINE_PATH.search(line)]


def _tracked(*patterns: str) -> list[Path]:
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z", "--", *patterns], cwd=ROOT, capture_output=True, timeout=60
        )
    except FileNotFoundError:
        pytest.skip("git is not installed")
    if out.returncode != 0:
        pytest.skip(f"{ROOT} is not a git checkout")
    return [ROOT / p for p in out.stdout.decode().split("\0") if p and (ROOT / p).is_file()]


def _text(path: Path) -> str | None:
    data = path.read_bytes()
    if b"\0" in data[:8192]:
        return None  # binary
    return data.decode("utf-8", errors="replace")


# ------------------------------------------------------------------------- the detectors
@pytest.mark.parametrize(
    "line",
    [
        "# load the kernels now (~0.5 s once per process)",
        '"""Unit quaternion of a rotation matrix (Shepperd\'s method; ~10 us)."""',
        "# measured: 161 -> 102 us per wake for five subscriptions",
        "# code that runs 0.15 ms back to back takes 0.44 ms after a sleep",
        "#: the first (cold) physics solve takes ~0.1 s on a loaded machine",
        "# 10-14 -> 3.6 us",
        "# one compiled linearisation costs 12 us",
        "# median 0.8 ms, p95 2.1 ms",
        "# about 8 s of solves for 30 000 samples",
        "# 3.6 us per call",
    ],
)
def test_a_measured_timing_in_a_comment_is_found(line):
    assert measured_timings(f"x = 1\n{line}\ny = 2\n") == [(2, line)]


@pytest.mark.parametrize(
    "line",
    [
        "# 0.6 s since the previous step > 0.5 s",
        "# 20 /s x 0.2 s = 4 -> capped",
        "#: solve budget (s) that lets the first solve finish",
        "# 5 N allowed after 50 ms from the slack start",
        '"""Idle time does not accumulate: after a 10 s pause one step is still max_rate * max_interval."""',
        "# one turn every 4 s",
        "# measured: 3 of 20 targets lost",
    ],
)
def test_a_parameter_with_its_unit_is_not_a_measured_timing(line):
    assert measured_timings(f"x = 1\n{line}\n") == []


def test_only_comments_and_docstrings_are_read():
    code = 'def f():\n    """Solve."""\n    return f"{t:.1f} ms per call", "~3 ms"  # the label\n'
    assert measured_timings(code) == []
    assert measured_timings(code.replace("# the label", "# the label, ~3 ms")) == [(3, "# the label, ~3 ms")]


def test_machine_paths_are_found_and_relative_ones_are_not():
    slash = "/"
    bad = [f"{slash}work{slash}main/.venv", f"see {slash}tmp{slash}x", f"({slash}root{slash}.cache)"]
    for line in bad:
        assert machine_paths(f"ok\n{line}\n") == [(2, line)]
    for line in ["out/tmp/run.json", "docs/robots.md", "~/ws/src", "https://example.org/a/b"]:
        assert machine_paths(line) == []


# ------------------------------------------------------------------------- the tree
@pytest.mark.process
def test_no_tracked_file_names_a_machine_path():
    """Every tracked text file: no absolute path into a machine's own folders."""
    hits = []
    for path in _tracked():
        text = _text(path)
        if text is not None:
            hits += [f"{path.relative_to(ROOT)}:{n}: {line}" for n, line in machine_paths(text)]
    assert not hits, "machine paths in the tree:\n" + "\n".join(hits)


@pytest.mark.process
def test_no_python_comment_states_a_measured_timing():
    """Every tracked .py file: no measured timing in a comment or docstring (they belong in the
    benchmarks and docs/benchmarks.md); units of parameters are fine."""
    files = _tracked("*.py")
    assert any(p.name == "closed_chain.py" for p in files)
    hits = []
    for path in files:
        hits += [f"{path.relative_to(ROOT)}:{n}: {t}" for n, t in measured_timings(path.read_text("utf-8"))]
    assert not hits, "measured timings in comments:\n" + "\n".join(hits)
