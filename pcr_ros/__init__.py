"""rclpy nodes around pcr_core: inverse (target -> the robot's tensions), simulator (tensions -> pose),
trajectory (setpoints + tracking error), and a one-process bringup. See msgs_doc/ for the contract."""

#: The node executables (setup.py's EXECUTABLES; a test keeps the two equal).
NODE_EXECUTABLES = (
    "inverse_node",
    "simulator_node",
    "trajectory_node",
    "bringup",
    "inverse_lifecycle_node",
    "simulator_lifecycle_node",
)

#: A signal arrived while the node executable was importing its modules; runtime.run_nodes checks
#: this first and exits 0 at once.
early_signal = False


def _note_signal(signum, frame):
    """Only note the signal: raising here could land inside an extension module's initialisation
    (numpy importing datetime, say), which turns it into an ImportError traceback and exit 1. The
    imports take a second or two; the process exits 0 right after them."""
    global early_signal
    early_signal = True


def _node_process_setup():
    """A node executable (``ros2 run pcr_ros inverse_node``) imports this package first, before numpy:

    - SIGINT/SIGTERM during the seconds of imports before ``main`` end the process with exit 0 and no
      traceback once the imports are done (runtime.run_nodes installs the real handlers);
    - the BLAS runs on one thread unless the environment says otherwise: a node's dense solves are
      small, and a threaded BLAS's spinning workers compete with the node's executor and the loop's
      other processes for the cores (a cold inverse became seconds under load).

    Other importers (tests, the CLI) are left alone."""
    import os
    import signal
    import sys
    import threading

    exe = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    if exe not in NODE_EXECUTABLES:
        return
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _note_signal)
        signal.signal(signal.SIGTERM, _note_signal)


_node_process_setup()
