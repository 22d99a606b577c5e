"""pcr_ros: ament_python package (colcon) that is also a plain pip-installable Python package.

Two install layouts must both let ``ros2 run pcr_ros <exe>`` find ``<prefix>/lib/pcr_ros/<exe>``:

* colcon / ``setup.py install``: setup.cfg sends the console scripts to ``$base/lib/pcr_ros``.
* ``pip install .`` (wheel): console scripts go to ``<prefix>/bin``; small launchers shipped as
  data files in ``<prefix>/lib/pcr_ros`` forward to them (scripts/ros_launchers/).

Dependencies: the core (nodes, physics, ANN inference on numpy) is light; ``[train]`` adds PyTorch
(``pcr train``), ``[cluster]`` Dask (``pcr generate --scheduler``), ``[ros]`` ROS 2 Jazzy from PyPI
wheels (an apt / source Jazzy install provides them instead). Keep package.xml in step.
"""

import os
import subprocess
import sys
from glob import glob

from setuptools import find_packages, setup
from setuptools.command.install import install as _install

try:  # setuptools >= 59 ships its own install_data
    from setuptools.command.install_data import install_data as _install_data
except ImportError:  # pragma: no cover
    from distutils.command.install_data import install_data as _install_data

PACKAGE = "pcr_ros"
HERE = os.path.dirname(os.path.abspath(__file__))
#: ``ros2 run pcr_ros <exe>`` executables -> entry points.
EXECUTABLES = {
    "inverse_node": "pcr_ros.inverse_node:main",
    "simulator_node": "pcr_ros.simulator_node:main",
    "trajectory_node": "pcr_ros.trajectory_node:main",
    "bringup": "pcr_ros.bringup:main",
    # managed (lifecycle) versions: node names inverse_node / simulator_node
    "inverse_lifecycle_node": "pcr_ros.inverse_lifecycle_node:main",
    "simulator_lifecycle_node": "pcr_ros.simulator_lifecycle_node:main",
}
LAUNCHER_DIR = os.path.join("lib", PACKAGE)
#: colcon layout only: bin/pcr forwards to lib/pcr_ros/pcr, so that `pcr` is on the PATH that
#: sourcing install/setup.bash sets (a wheel has its own bin/pcr console script)
BIN_LAUNCHER = ("bin", ["scripts/pcr"])


def _colcon_layout(cmd) -> bool:
    """True when the console scripts go to <data dir>/lib/pcr_ros (setup.cfg: colcon / setup.py install)."""
    install = cmd.get_finalized_command("install")
    scripts_dir = os.path.normpath(os.path.abspath(install.install_scripts))
    launcher_dir = os.path.normpath(os.path.abspath(os.path.join(cmd.install_dir, LAUNCHER_DIR)))
    return scripts_dir == launcher_dir


class install_data(_install_data):
    """colcon layout: skip the lib/pcr_ros launchers (the console scripts are there), add bin/pcr;
    wheel layout: the other way round."""

    def finalize_options(self):
        super().finalize_options()
        drop = LAUNCHER_DIR if _colcon_layout(self) else BIN_LAUNCHER[0]
        self.data_files = [
            entry
            for entry in self.data_files
            if not (isinstance(entry, tuple) and os.path.normpath(entry[0]) == drop)
        ]


class install(_install):
    """After a colcon / ``setup.py install``: compile the numba kernels of the installed copy
    (``pcr warmup``), so that the first ``ros2 run`` / ``ros2 launch`` does not spend minutes doing
    it. Skipped while pip stages a wheel (``--root``) and with PCR_SKIP_WARMUP=1."""

    def run(self):
        super().run()
        if self.root or os.environ.get("PCR_SKIP_WARMUP"):
            return
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (self.install_lib, env.get("PYTHONPATH")) if p)
        print(
            "pcr_ros: compiling the numba kernels (pcr warmup; a few minutes, once per install)", flush=True
        )
        code = "from pcr_core.warmup import compile_kernels; print(compile_kernels(print))"
        res = subprocess.run([sys.executable, "-c", code], env=env, cwd=self.install_lib)
        if res.returncode:
            print("pcr_ros: warning: pcr warmup failed; the first node start compiles instead", flush=True)


try:
    from setuptools.command.editable_wheel import editable_wheel as _editable_wheel
except ImportError:  # pragma: no cover - setuptools < 64 has no PEP 660 editable installs
    _editable_wheel = None

CMDCLASS = {"install_data": install_data, "install": install}
if _editable_wheel is not None:

    class editable_wheel(_editable_wheel):
        """Install data_files in ``pip install -e .`` too.

        setuptools' editable_wheel asks ``distribution.has_data()``, which does not exist (the method is
        ``has_data_files``), so the ament marker and the lib/pcr_ros launchers would be left out.
        """

        def _run_install(self, category):
            super()._run_install(category)
            dist = self.distribution
            if category == "data" and not hasattr(dist, "has_data") and dist.has_data_files():
                self.run_command("install_data")

    CMDCLASS["editable_wheel"] = editable_wheel


#: the one PyTorch pin (run.sh installs the same): a bare ``torch`` pulls a multi-GB CUDA build
TORCH_PIN = "torch==2.13.0"


def _files(pattern):
    """Files matching ``pattern`` (relative to this file), as relative paths (what data_files wants)."""
    return sorted(os.path.relpath(p, HERE) for p in glob(os.path.join(HERE, pattern)) if os.path.isfile(p))


def _readme():
    path = os.path.join(HERE, "README.md")
    if not os.path.exists(path):
        return ""
    with open(path, encoding="utf-8") as f:
        return f.read()


setup(
    name=PACKAGE,
    version="0.1.0",
    description="Real-time inverse statics of tendon-driven parallel continuum robots, with ROS 2 nodes",
    long_description=_readme(),
    long_description_content_type="text/markdown",
    license="Apache-2.0",
    maintainer="pcr_ros developers",
    maintainer_email="pcr@example.com",
    python_requires=">=3.11",
    packages=find_packages(include=["pcr_core", "pcr_core.*", "pcr_ros", "pcr_ros.*"]),
    # shipped model files (pcr_core/models/<name>/...), whatever their extension
    package_data={"pcr_core": ["models/*", "models/**/*"]},
    exclude_package_data={"": ["*.pyc", "__pycache__/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", _files("launch/*.launch.py")),
        (f"share/{PACKAGE}/msgs_doc", _files("msgs_doc/*.md")),
        (f"share/{PACKAGE}/config", _files("config/*.yaml")),
        (LAUNCHER_DIR, [f"scripts/ros_launchers/{name}" for name in EXECUTABLES]),
        BIN_LAUNCHER,
    ],
    install_requires=[
        "numpy",
        "scipy",
        "numba",
        "quadprog",
        "pyyaml",
        "tqdm",
        "matplotlib",
        "rosbags",  # rosbag2 (MCAP) recording of runs, pure Python
    ],
    extras_require={
        "train": [TORCH_PIN],
        "cluster": ["dask[distributed]"],
        # ROS 2 Jazzy from PyPI wheels; users of an apt/colcon Jazzy install already have these.
        "ros": [
            "ros-jazzy-rclpy",
            "ros-jazzy-common-interfaces",
            "ros-jazzy-std-srvs",  # inverse_node's operator services
            "ros-jazzy-rmw-fastrtps-cpp",
            "ros-jazzy-rcl-lifecycle",  # the managed nodes (rclpy.lifecycle)
            "ros-jazzy-lifecycle-msgs",
        ],
        "test": ["pytest", "pytest-xdist", "ruff==0.17.7"],  # xdist: ./run.sh test's parallel workers
    },
    zip_safe=False,
    cmdclass=CMDCLASS,
    entry_points={
        "console_scripts": ["pcr=pcr_core.cli.main:main"]
        + [f"{name}={target}" for name, target in EXECUTABLES.items()],
        # `pcr` sub-commands: each names a register(subparsers) function (see pcr_core/cli/main.py)
        "pcr.commands": [
            "calibrate = pcr_core.cli.calibrate:register",
            "learning = pcr_core.cli.learning:register",
            "statics = pcr_core.cli.statics:register",
            "warmup = pcr_core.cli.warmup:register",
            "workspace = pcr_core.cli.workspace:register",
            "ros = pcr_ros.cli:register",
            "closed_loop = pcr_ros.bench.closed_loop:register",
        ],
    },
)
