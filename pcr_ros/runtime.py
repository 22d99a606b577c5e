"""Process entry points: ``--help`` without ROS, rclpy init/spin, clean shutdown on Ctrl-C / SIGTERM."""
from __future__ import annotations

import sys
from typing import Callable, Sequence

from pcr_ros.params import Param, help_text


class StartupError(Exception):
    """A node cannot start (invalid start-up parameter, unreadable model file): exit 2 with the reason."""


def wants_help(argv: Sequence[str]) -> bool:
    args = list(argv[1:])
    if "--ros-args" in args:
        args = args[:args.index("--ros-args")]
    return "-h" in args or "--help" in args


def user_args(argv: Sequence[str]) -> list[str]:
    """Arguments before/after --ros-args ... (ROS arguments stripped), program name excluded."""
    from rclpy.utilities import remove_ros_args

    return remove_ros_args(args=list(argv))[1:]


#: Executor of a node process: env PCR_ROS_EXECUTOR = single (default) | multi.
EXECUTOR_ENV = "PCR_ROS_EXECUTOR"


def make_executor(kind: str, n_nodes: int):
    """rclpy executor: 'single' (SingleThreadedExecutor) or 'multi' (MultiThreadedExecutor).
    (rclpy.experimental.EventsExecutor of Jazzy delivered no message in our tests: not offered.)"""
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor

    if kind == "multi":
        return MultiThreadedExecutor(num_threads=n_nodes + 1)
    if kind in ("", "single"):
        return SingleThreadedExecutor()
    raise StartupError(f"{EXECUTOR_ENV}={kind!r}: use single or multi")


def run_nodes(factories: Sequence[Callable[[], object]], argv=None, title: str = "",
              specs: Sequence[Param] = (), executor: str | None = None) -> int:
    """Create the nodes, spin them until Ctrl-C / SIGTERM or until a node's ``finished`` future is done.

    A node may expose ``finished`` (rclpy Future) and ``exit_code`` (int): the process then ends
    when its job is done (trajectory node after its cycles). ``executor``: see ``make_executor``
    (default: env PCR_ROS_EXECUTOR, else single).
    """
    argv = list(sys.argv if argv is None else argv)
    if wants_help(argv):
        print(help_text(title, specs))
        return 0
    import rclpy
    import os

    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=argv)
    nodes = []
    rc = 0
    try:
        kind = os.environ.get(EXECUTOR_ENV, "single") if executor is None else executor
        ex = make_executor(kind.strip().lower(), len(factories))
        for make in factories:
            nodes.append(make())
        for node in nodes:
            ex.add_node(node)
        finishing = [n for n in nodes if getattr(n, "finished", None) is not None]
        if finishing:
            ex.spin_until_future_complete(finishing[0].finished)
            rc = int(getattr(finishing[0], "exit_code", 0) or 0)
        else:
            ex.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupError as exc:
        print(f"{title.split(':')[0] or 'pcr_ros'}: error: {exc}", file=sys.stderr)
        rc = 2
    finally:
        for node in reversed(nodes):
            try:
                close = getattr(node, "close", None)
                if close is not None:
                    close()
                node.destroy_node()
            except Exception:  # shutting down: nothing useful left to do with it
                pass
        rclpy.try_shutdown()
    return rc
