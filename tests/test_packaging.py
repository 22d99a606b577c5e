"""Install layouts: what ``ros2 run pcr_ros <exe>`` needs (ament index -> <prefix>/lib/pcr_ros/<exe>).

ros2cli is not on the registries, so the look-up it does is done here with ament_index_python, after
(a) a plain ``pip install`` of the package (wheel) into a fresh prefix, (b) a colcon-style
``setup.py install`` (what colcon's ament_python build runs), and (c) in the venv running the tests.
"""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from pcr_ros import NODE_EXECUTABLES

pytestmark = pytest.mark.process

ROOT = Path(__file__).resolve().parents[1]
EXECUTABLES = NODE_EXECUTABLES  # the package's own list (its early set-up keys on these names)
PY_VER = f"python{sys.version_info.major}.{sys.version_info.minor}"
IGNORE = shutil.ignore_patterns(
    ".git",
    ".venv",
    "build",
    "install",
    "log",
    "out",
    "*.egg-info",
    "__pycache__",
    ".pytest_cache",
    "*.pyc",
    "docs",
    "tests",
)


def _source_copy(tmp: Path) -> Path:
    """The package sources, copied (an in-tree build would leave build/ behind)."""
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=IGNORE)
    return src


def _package_prefix(prefix: Path) -> Path:
    from ament_index_python.packages import get_package_prefix

    old = os.environ.get("AMENT_PREFIX_PATH")
    os.environ["AMENT_PREFIX_PATH"] = str(prefix)
    try:
        return Path(get_package_prefix("pcr_ros"))
    finally:
        if old is None:
            del os.environ["AMENT_PREFIX_PATH"]
        else:
            os.environ["AMENT_PREFIX_PATH"] = old


def _run_help(exe: Path, pythonpath: Path | None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    return subprocess.run([str(exe), "--help"], env=env, capture_output=True, text=True, timeout=120, cwd="/")


def _check_executables(prefix: Path, pythonpath: Path | None):
    found = _package_prefix(prefix)
    assert found == prefix
    assert (found / "share/ament_index/resource_index/packages/pcr_ros").is_file()
    assert (found / "share/pcr_ros/package.xml").is_file()
    assert (found / "share/pcr_ros/launch/pcr.launch.py").is_file()
    for name in EXECUTABLES:
        exe = found / "lib" / "pcr_ros" / name
        assert exe.is_file(), exe
        assert os.access(exe, os.X_OK), f"{exe} is not executable"
        res = _run_help(exe, pythonpath)
        assert res.returncode == 0, (name, res.stdout, res.stderr)
        assert name in res.stdout, res.stdout  # the node's own help, not some other program's
        if name != "bringup":
            assert "ROS parameters" in res.stdout


def _import_location(python_cmd: list[str], pythonpath: Path, module: str) -> Path:
    out = subprocess.run(
        python_cmd + ["-c", f"import {module}; print({module}.__file__)"],
        env=dict(os.environ, PYTHONPATH=str(pythonpath)),
        capture_output=True,
        text=True,
        check=True,
        cwd="/",
    ).stdout.strip()
    return Path(out)


@pytest.fixture(scope="module")
def pip_prefix(tmp_path_factory):
    """``pip install --no-deps <copy of the sources>`` into a fresh prefix (dependencies: this venv)."""
    tmp = tmp_path_factory.mktemp("pip")
    src = _source_copy(tmp)
    prefix = tmp / "prefix"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--no-deps",
            "--no-build-isolation",
            "--no-warn-script-location",
            "--ignore-installed",
            "--prefix",
            str(prefix),
            str(src),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    return src, prefix


def test_pip_install_ros2_run_lookup(pip_prefix):
    src, prefix = pip_prefix
    site = prefix / "lib" / PY_VER / "site-packages"
    # the executables run the installed copy, not the source tree
    assert _import_location([sys.executable], site, "pcr_ros").is_relative_to(site)
    _check_executables(prefix, site)
    # a plain wheel puts console scripts in bin/, the lib/pcr_ros launchers forward to them
    for name in EXECUTABLES + ("pcr",):
        assert os.access(prefix / "bin" / name, os.X_OK)
    assert (prefix / "bin" / "pcr").read_text().startswith("#!") and "pcr_core.cli.main" in (
        prefix / "bin" / "pcr"
    ).read_text()


def test_pip_install_ships_model_files(pip_prefix):
    src, prefix = pip_prefix
    site = prefix / "lib" / PY_VER / "site-packages"
    shipped = [
        p.relative_to(src)
        for p in (src / "pcr_core" / "models").rglob("*")
        if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc"
    ]
    assert shipped, "no model files in pcr_core/models"
    for rel in shipped:
        assert (site / rel).is_file(), f"{rel} missing from the wheel install"


def test_launcher_falls_back_to_python_module(tmp_path):
    """Without <prefix>/bin/<exe> (a partial install) the launcher runs ``python3 -m pcr_ros.<exe>``."""
    prefix = tmp_path / "prefix"
    (prefix / "lib" / "pcr_ros").mkdir(parents=True)
    (prefix / "bin").mkdir()
    wrapper = prefix / "bin" / "python3"  # this interpreter, venv included
    wrapper.write_text(f'#!/bin/sh\nexec "{sys.executable}" "$@"\n')
    wrapper.chmod(0o755)
    launcher = prefix / "lib" / "pcr_ros" / "trajectory_node"
    shutil.copy2(ROOT / "scripts" / "ros_launchers" / "trajectory_node", launcher)
    res = _run_help(launcher, ROOT)
    assert res.returncode == 0, res.stderr
    assert "trajectory_node" in res.stdout


def test_launchers_are_one_executable_per_entry_point():
    launchers = ROOT / "scripts" / "ros_launchers"
    assert sorted(p.name for p in launchers.iterdir()) == sorted(EXECUTABLES)
    texts = {p.read_text() for p in launchers.iterdir()}
    assert len(texts) == 1, "launchers differ (they are one script, named per executable)"
    for p in launchers.iterdir():
        assert p.stat().st_mode & stat.S_IXUSR
    setup_py = (ROOT / "setup.py").read_text()
    for name in EXECUTABLES:
        assert f'"{name}": "pcr_ros.{name}:main"' in setup_py
    block = setup_py.split("EXECUTABLES = {", 1)[1].split("}", 1)[0]
    assert block.count(":main") == len(EXECUTABLES), "setup.py has an executable pcr_ros does not know"


@pytest.mark.parametrize("exe", ["inverse_lifecycle_node", "trajectory_node", "pcr"])
def test_node_processes_run_blas_on_one_thread(exe):
    """A node executable's process sets OPENBLAS/OMP/MKL_NUM_THREADS to 1 before numpy loads (unless
    the environment sets them); any other importer is left alone."""
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    code = (
        "import sys; sys.argv[0] = sys.argv[1]; import pcr_ros, numpy, os; "
        "print(os.environ.get('OPENBLAS_NUM_THREADS'), os.environ.get('OMP_NUM_THREADS'))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, f"/some/bin/{exe}"], env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    assert out == (["1", "1"] if exe in EXECUTABLES else ["None", "None"]), out
    env["OPENBLAS_NUM_THREADS"] = "2"
    out = subprocess.run(
        [sys.executable, "-c", code, f"/some/bin/{exe}"], env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    assert out[0] == "2", out


def test_colcon_style_install(tmp_path):
    """What colcon's ament_python build does: setup.py install --prefix install/pcr_ros, scripts dir
    from setup.cfg ($base/lib/pcr_ros), PYTHONPATH = install/pcr_ros/lib/pythonX.Y/site-packages."""
    src = _source_copy(tmp_path)
    build = tmp_path / "build" / "pcr_ros"
    install = tmp_path / "install" / "pcr_ros"
    site = install / "lib" / PY_VER / "site-packages"
    site.mkdir(parents=True)
    build.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(site), PCR_SKIP_WARMUP="1")  # warm-up: minutes, checked by hand
    res = subprocess.run(
        [
            sys.executable,
            "setup.py",
            "egg_info",
            "--egg-base",
            str(build),
            "build",
            "--build-base",
            str(build / "build"),
            "install",
            "--prefix",
            str(install),
            "--record",
            str(build / "install.log"),
            "--single-version-externally-managed",
        ],
        cwd=src,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert (install / "share/ament_index/resource_index/packages/pcr_ros").is_file()
    assert [p.name for p in (install / "bin").iterdir()] == ["pcr"], (
        "colcon layout: bin/ has the pcr launcher only"
    )
    res = subprocess.run(
        [str(install / "bin" / "pcr"), "--version"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        cwd="/",
    )
    assert res.returncode == 0 and res.stdout.startswith("pcr "), res.stdout + res.stderr
    for name in EXECUTABLES:
        text = (install / "lib" / "pcr_ros" / name).read_text()
        # the console script itself (interpreter shebang), not the pip launcher
        assert text.startswith("#!") and "python" in text.splitlines()[0], text[:200]
    _check_executables(install, site)


def test_installed_venv_layout():
    """The venv running the tests (./run.sh setup installs pcr_ros there, editable)."""
    from importlib import metadata

    purelib = sysconfig.get_paths()["purelib"]
    if not any(d.metadata["Name"] == "pcr_ros" for d in metadata.distributions(path=[purelib])):
        # e.g. colcon test: the colcon install's egg-info is on PYTHONPATH, nothing is in this venv
        pytest.skip("pcr_ros is not pip-installed into this interpreter's site-packages (./run.sh setup)")
    prefix = Path(sysconfig.get_paths()["data"])
    _check_executables(prefix, None)


def test_ci_runs_exactly_the_readme_test_command():
    import re

    readme = (ROOT / "README.md").read_text()
    quick = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```bash\n(.*?)```", quick, re.S).group(1)
    commands = [line.split("#", 1)[0].strip() for line in block.splitlines() if line.split("#", 1)[0].strip()]
    assert commands == ["./run.sh demo", "./run.sh test"], commands
    ci = ROOT / ".ci" / "run"
    assert os.access(ci, os.X_OK)
    ci_cmds = [
        line.strip()
        for line in ci.read_text().splitlines()
        if line.strip() and not line.lstrip().startswith(("#", "set ", "cd "))
    ]
    # the style gate first, then exactly the README's test command
    assert ci_cmds == ["./run.sh lint", f"exec {commands[1]}"], ci_cmds
    assert os.access(ROOT / "run.sh", os.X_OK)


#: top-level import -> the package.xml key that provides it (None: optional, documented pip-only)
IMPORT_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "numba": "python3-numba",
    "llvmlite": "python3-numba",  # numba's own code generator (a dependency of numba)
    "quadprog": "quadprog-pip",
    "yaml": "python3-yaml",
    "tqdm": "python3-tqdm",
    "matplotlib": "python3-matplotlib",
    "mpl_toolkits": "python3-matplotlib",
    "rosbags": "python3-rosbags-pip",
    "torch": "python3-torch",
    "dask": None,
}


def _third_party_imports():
    import ast

    names = set()
    for path in [*ROOT.glob("pcr_core/**/*.py"), *ROOT.glob("pcr_ros/**/*.py"), *ROOT.glob("launch/*.py")]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names.add(node.module.split(".")[0])
    return names - set(sys.stdlib_module_names) - {"pcr_core", "pcr_ros"}


def test_package_xml_declares_every_import():
    """rosdep installs what the code imports: each third-party import has its key in package.xml
    (ROS packages by their own name), and no key is left without an import."""
    import xml.etree.ElementTree as ET

    xml = ET.parse(ROOT / "package.xml").getroot()
    assert xml.get("format") == "3"
    keys = {e.text.strip() for e in xml if e.tag.endswith("depend")}
    assert "ament_python" not in keys, "ament_python is a build type, not a rosdep key"
    assert xml.find("export/build_type").text == "ament_python"
    imports = _third_party_imports()
    unknown = {
        m
        for m in imports
        if m not in IMPORT_KEYS
        and not m.endswith(("_msgs", "_srvs", "_interfaces"))
        and m not in ("rclpy", "launch", "launch_ros", "ament_index_python")
    }
    assert not unknown, f"new third-party imports {unknown}: add their rosdep key to package.xml and here"
    needed = {IMPORT_KEYS.get(m, m) for m in imports} - {None}
    assert needed <= keys, f"package.xml lacks {sorted(needed - keys)}"
    assert {"ros2launch"} <= keys  # `ros2 launch pcr_ros pcr.launch.py`


def test_core_install_is_light():
    """``pip install .`` brings no torch and no dask; [train] and [cluster] do (torch pinned)."""
    import re

    setup_py = (ROOT / "setup.py").read_text()
    core = setup_py.split("install_requires=[", 1)[1].split("]", 1)[0]
    assert "torch" not in core and "dask" not in core
    assert re.search(r'TORCH_PIN = "torch==2\.13\.0"', setup_py)
    assert '"train": [TORCH_PIN]' in setup_py and '"cluster": ["dask[distributed]"]' in setup_py
    assert "os.chdir" not in setup_py
    from importlib import metadata

    try:
        reqs = metadata.requires("pcr_ros") or []
    except metadata.PackageNotFoundError:
        pytest.skip("pcr_ros not installed")
    unconditional = [r for r in reqs if "extra ==" not in r]
    assert not [r for r in unconditional if r.startswith(("torch", "dask"))], unconditional
    assert any(r.startswith("torch==2.13.0") and "train" in r for r in reqs), reqs


def test_run_sh_setup_check_is_a_stamp_comparison():
    """Every ./run.sh call checks the set-up; that check must not import torch/rclpy or run pip."""
    text = (ROOT / "run.sh").read_text()
    body = text.split("venv_ok() {", 1)[1].split("\n}", 1)[0]
    assert "STAMP" in body and "import" not in body and "pip" not in body, body


def test_shipped_params_file_matches_the_nodes():
    """config/pcr_params.yaml (for --params-file) names declared parameters with their types and
    defaults, and is installed to share/pcr_ros/config."""
    import importlib

    import yaml

    pytest.importorskip("rclpy")
    data = yaml.safe_load((ROOT / "config" / "pcr_params.yaml").read_text())
    assert set(data) == {"inverse_node", "simulator_node", "trajectory_node"}
    for node, section in data.items():
        specs = {p.name: p for p in importlib.import_module(f"pcr_ros.{node}").PARAMS}
        values = section["ros__parameters"]
        assert values, node
        for name, value in values.items():
            assert name in specs, f"{node}: {name} is not a parameter"
            spec = specs[name]
            assert type(value) is spec.type, f"{node}.{name}: {value!r} is not a {spec.type.__name__}"
            assert value == spec.default, f"{node}.{name}: {value!r} != default {spec.default!r}"
    assert '(f"share/{PACKAGE}/config", _files("config/*.yaml"))' in (ROOT / "setup.py").read_text()
