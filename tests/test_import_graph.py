"""The import graph: learning does not depend on the dataset generator (it reads datasets through
pcr_core.dataset_file and files through pcr_core.io) nor on the benchmarks (the paper's numbers are
pcr_core.paper, the machine record pcr_core.machine). The pcr_core -> ROS direction is checked in
the CLI/packaging tests."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "pcr_core"
GENERATOR = "pcr_core.dataset"
BENCH = "pcr_core.bench"


def imported_modules(path: Path) -> set:
    """Every module a file imports, at module level or inside functions (absolute names)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the file's package
                parts = path.relative_to(PKG.parent).with_suffix("").parts[: -node.level]
                base = ".".join(parts + ((node.module,) if node.module else ()))
            else:
                base = node.module or ""
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names)
    return names


def _learning_files():
    return sorted((PKG / "learning").glob("*.py"))


def test_the_checker_sees_lazy_and_from_imports(tmp_path):
    f = tmp_path / "probe.py"
    f.write_text("def f():\n    from pcr_core import dataset\n    import pcr_core.io\n")
    got = imported_modules(f)
    assert GENERATOR in got and "pcr_core.io" in got


@pytest.mark.parametrize("path", _learning_files(), ids=lambda p: p.name)
def test_learning_never_imports_the_dataset_generator(path):
    assert GENERATOR not in imported_modules(path), f"{path.name} imports {GENERATOR}"


def imports_bench(names: set) -> bool:
    return any(n == BENCH or n.startswith(BENCH + ".") for n in names)


def test_the_checker_sees_bench_imports_in_every_form(tmp_path):
    forms = ["from pcr_core.bench.common import PAPER", "from pcr_core import bench", "import pcr_core.bench"]
    for i, line in enumerate(forms):
        f = tmp_path / f"probe{i}.py"
        f.write_text(f"def f():\n    {line}\n")
        assert imports_bench(imported_modules(f)), line
    f = tmp_path / "clean.py"
    f.write_text("from pcr_core.paper import PAPER\nfrom pcr_core import machine\n")
    assert not imports_bench(imported_modules(f))


@pytest.mark.parametrize("path", _learning_files(), ids=lambda p: p.name)
def test_learning_never_imports_the_benchmarks(path):
    assert not imports_bench(imported_modules(path)), f"{path.name} imports {BENCH}"


@pytest.mark.parametrize("name", ["paper.py", "machine.py", "loop_correction.py"])
def test_shared_modules_import_neither_benchmarks_nor_learning(name):
    names = imported_modules(PKG / name)
    assert not imports_bench(names)
    assert not any(n.startswith("pcr_core.learning") for n in names)


@pytest.mark.parametrize("name", ["io.py", "dataset_file.py", "tension_vector.py"])
def test_shared_helpers_do_not_import_the_generator(name):
    assert GENERATOR not in imported_modules(PKG / name)


@pytest.mark.process
def test_loading_and_evaluating_a_model_does_not_load_the_generator():
    code = (
        "import sys\n"
        "import pcr_core.learning.model, pcr_core.learning.model_file, pcr_core.learning.evaluation\n"
        "import pcr_core.learning.report, pcr_core.learning.training, pcr_core.dataset_file\n"
        "from pcr_core import InverseModel\n"
        "InverseModel.load()\n"
        f"print({GENERATOR!r} in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


@pytest.mark.process
def test_the_statics_load_without_the_inverse():
    """Importing the closed-chain statics loads neither the inverse nor its QP solver; the inverse
    facade (what nodes and the CLI use) loads them with itself, never at a first physics solve."""
    code = (
        "import sys; import pcr_core.closed_chain; "
        "a = {'pcr_core.inverse', 'pcr_core.inverse_tracking', 'quadprog'} & set(sys.modules); "
        "import pcr_core.inverse_modes; b = {'pcr_core.inverse', 'quadprog'} <= set(sys.modules); "
        "print(sorted(a), b)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["[]", "True"], out.stdout
