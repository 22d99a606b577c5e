"""Process entry points: ``--help`` without ROS, rclpy init/spin, clean shutdown on Ctrl-C / SIGTERM.

Signals: SIGINT and SIGTERM end a node process with exit code 0 at any moment. While the modules
import (before ``main``), ``pcr_ros/__init__`` has already installed handlers that note the signal
(run_nodes then exits 0 at once). While the kernels compile (a first start after an install) the
first signal ends the process at once with one line on stderr (numba writes each cache file whole,
so what was compiled stays cached and the next start compiles the rest). Before that it raises
``Shutdown`` in the main thread; afterwards it only sets a flag, checked between the start-up steps
(rclpy init, each node built) and between the executor's wakes. rclpy's own signal handler is not
installed: it shuts the context down from a thread of its own at once, so that a node logging at
that moment (a ready line, a timer's warning) fails to reach /rosout ("Failed to publish log
message to rosout"). Here the executor stops first and the teardown (nodes' ``close()``: files
written, nodes destroyed, rclpy shut down) runs with the context still up. Every later signal is
ignored, so the teardown always completes, whatever ``ros2 launch`` sends on Ctrl-C.
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path
from typing import Callable, Sequence

from pcr_ros.params import Param, declare, help_text


class StartupError(Exception):
    """A node cannot start (invalid start-up parameter, unreadable model file): exit 2 with the reason."""


def startup_values(node, specs: Sequence[Param]) -> dict:
    """Declare ``specs`` on ``node`` (:func:`pcr_ros.params.declare`); their start-up values, or
    StartupError with the reason if one is invalid (the node exits 2 in one line)."""
    try:
        return declare(node, specs)
    except ValueError as exc:
        raise StartupError(str(exc)) from None


class Shutdown(BaseException):
    """SIGINT / SIGTERM received (BaseException: library code catching ``Exception`` lets it through)."""


_stopping = False
_spinning = False
_signalled = False
_compiling = ""  # the process's name while ensure_compiled compiles, else ""


def _on_signal(signum, frame):
    global _stopping, _signalled
    _signalled = True
    if _stopping:
        return  # a second signal (e.g. launch's own SIGINT after the group's) must not cut the teardown
    _stopping = True
    if _compiling:
        _exit_compiling(signum)
    if not _spinning:
        raise Shutdown(signum)
    # nodes built: run_nodes sees the flag at the next checkpoint or wake; raising here could land
    # where Python swallows exceptions (gc callbacks, __del__)


def _exit_compiling(signum) -> None:
    """A signal during the first-start compile: one line, exit 0 now. Raising instead lands inside
    numba or llvmlite (a ``__del__`` swallows it with an "Exception ignored" traceback and the
    compile goes on for minutes; an import turns it into an ImportError traceback). Nothing is set up
    yet (no rclpy, no node, no file of ours open), and numba writes each cache file to a temporary
    name and renames it into place, so the cache holds whole kernels only."""
    try:
        sys.stderr.write(
            f"{_compiling}: {signal.Signals(signum).name} during the kernel compile: stopped; the kernels "
            "compiled so far stay cached, the next start compiles the rest\n"
        )
        sys.stderr.flush()
    finally:
        os._exit(0)


def install_signal_handlers() -> None:
    """Python-level SIGINT/SIGTERM handlers (before ``rclpy.init``, which chains its own to them)."""
    global _stopping, _spinning, _signalled
    _stopping = _spinning = _signalled = False
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)


def _checkpoint() -> None:
    """Raise ``Shutdown`` if a signal came: the handler's own exception can be swallowed when the
    signal lands in a ``__del__`` or a gc callback ("Exception ignored in ...")."""
    if _stopping and _signalled:
        raise Shutdown(0)


def interrupted() -> bool:
    """True if the last ``run_nodes`` was ended by SIGINT / SIGTERM."""
    return _stopping and _signalled


def _set_spinning(value: bool) -> None:
    global _spinning
    _spinning = value


def _compile_if_needed(name: str, in_main: bool) -> None:
    """``pcr_core.warmup.ensure_compiled`` with its progress lines on stderr; a signal meanwhile ends
    the process (``_exit_compiling``) when the handlers are ours (main thread)."""
    global _compiling
    from pcr_core.warmup import ensure_compiled, needs_compile

    if not needs_compile():
        return
    _compiling = name if in_main else ""
    try:
        ensure_compiled(lambda m: print(f"{name}: {m}", file=sys.stderr, flush=True))
    finally:
        _compiling = ""


def _ignore_signals() -> None:
    global _stopping
    _stopping = True


def params_files(argv: Sequence[str]) -> list[str]:
    """The ``--params-file FILE`` arguments of the ``--ros-args`` sections of ``argv`` (rcl's syntax:
    a section runs from ``--ros-args`` to ``--`` or the end)."""
    files, in_ros, i = [], False, 0
    argv = list(argv)
    while i < len(argv):
        a = argv[i]
        if a == "--ros-args":
            in_ros = True
        elif a == "--":
            in_ros = False
        elif in_ros and a == "--params-file":
            if i + 1 >= len(argv):
                raise StartupError("--params-file needs a file name")
            files.append(argv[i + 1])
            i += 1
        i += 1
    return files


def check_params_file(path: str) -> None:
    """StartupError with the reason unless ``path`` is a readable YAML file of ROS parameters
    (``node_name: {ros__parameters: {...}}``), checked before any start-up work so that a typo
    costs one line, not a compile and a traceback. A missing or unreadable file is worded as every
    other file the project reads (``pcr_core.io``): ``--params-file PATH: no such file``."""
    import yaml

    from pcr_core.errors import PCRInputError
    from pcr_core.io import _check_readable

    try:
        _check_readable(Path(path), "YAML file")
        with open(path, encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
    except PCRInputError as exc:
        raise StartupError(f"--params-file {exc}") from None
    except OSError as exc:  # gone or locked between the two opens
        raise StartupError(
            f"--params-file {path}: cannot read the YAML file ({exc.strerror or exc})"
        ) from None
    except UnicodeDecodeError:
        raise StartupError(f"--params-file {path}: not a YAML text file (binary content)") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise StartupError(f"--params-file {path}: invalid YAML{where}: {problem}") from None
    if not isinstance(data, dict) or not all(
        isinstance(v, dict) and isinstance(v.get("ros__parameters", {}), dict) for v in data.values()
    ):
        raise StartupError(
            f"--params-file {path}: not a ROS parameter file (expected node_name: {{ros__parameters: "
            "{name: value}}})"
        )


def _first_line(exc: Exception) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def wants_help(argv: Sequence[str]) -> bool:
    args = list(argv[1:])
    if "--ros-args" in args:
        args = args[: args.index("--ros-args")]
    return "-h" in args or "--help" in args


#: Executor of a node process: env PCR_ROS_EXECUTOR = single (default) | multi.
EXECUTOR_ENV = "PCR_ROS_EXECUTOR"
#: Garbage-collector policy of a node process: env PCR_ROS_GC = timer (default) | freeze | default.
GC_ENV = "PCR_ROS_GC"


def make_executor(kind: str, n_nodes: int):
    """rclpy executor: 'single' (SingleThreadedExecutor) or 'multi' (MultiThreadedExecutor).
    (rclpy.experimental.EventsExecutor of Jazzy delivered no message in our tests: not offered.)"""
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor

    if kind == "multi":
        return MultiThreadedExecutor(num_threads=n_nodes + 1)
    if kind in ("", "single"):
        return SingleThreadedExecutor()
    raise StartupError(f"{EXECUTOR_ENV}={kind!r}: use single or multi")


def run_nodes(
    factories: Sequence[Callable[[], object]],
    argv=None,
    title: str = "",
    specs: Sequence[Param] = (),
    executor: str | None = None,
) -> int:
    """Create the nodes, spin them until Ctrl-C / SIGTERM or until a node's ``finished`` future is done.

    A node may expose ``finished`` (rclpy Future) and ``exit_code`` (int): the process then ends
    when its job is done (trajectory node after its cycles), and ``close()``, called after spinning
    stops (also on a signal), e.g. to write its files. ``executor``: see ``make_executor`` (default:
    env PCR_ROS_EXECUTOR, else single).
    """
    argv = list(sys.argv if argv is None else argv)
    if wants_help(argv):
        try:
            print(help_text(title, specs), flush=True)
        except BrokenPipeError:  # `inverse_node --help | head`
            sys.stdout = None
        return 0
    import pcr_ros

    nodes = []
    rc = 0
    in_main = _in_main_thread()
    if in_main:
        install_signal_handlers()
    if pcr_ros.early_signal:  # signalled during the imports (checked after our handlers are in place,
        return 0  # so that no signal falls between the two)
    from pcr_ros.node_common import GC

    initialised = False
    waker = None
    try:
        import rclpy
        from rclpy.executors import ExternalShutdownException
        from rclpy.signals import SignalHandlerOptions

        try:
            for path in params_files(argv):  # a missing or broken file: one line before any work
                check_params_file(path)
            # before rclpy.init: compiles (minutes) only on the first start after an install, with a log line
            _compile_if_needed(title.split(":")[0] or "pcr_ros", in_main)
            # from here on a signal only sets the flag, checked between the steps below: raised
            # inside a library callback (numba loading its cached kernels while a node is built) it
            # would be swallowed with an "Exception ignored" traceback
            _set_spinning(True)
            _checkpoint()
            try:
                # in the main thread our handlers stop the executor (see the module docstring); rclpy's
                # default elsewhere
                rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO if in_main else None)
            except Exception as exc:  # rcl's own refusal of --ros-args (a parse error of a params file)
                raise StartupError(f"invalid --ros-args: {_first_line(exc)}") from None
            initialised = True
            kind = os.environ.get(EXECUTOR_ENV, "single") if executor is None else executor
            ex = make_executor(kind.strip().lower(), len(factories))
            for make in factories:
                _checkpoint()
                nodes.append(make())
            for node in nodes:
                ex.add_node(node)
            from pcr_core.warmup import LATE

            # built and warmed up: from here on nothing compiles (a call needing a new kernel
            # specialisation fails at once) and any late compile or import shows in /diagnostics
            LATE.arm()
            policy = os.environ.get(GC_ENV, "timer").strip().lower()
            GC.start(nodes[0] if nodes else None, policy)
            finishing = [n for n in nodes if getattr(n, "finished", None) is not None]
            if in_main and nodes:
                waker = _Waker(nodes[0])
            _checkpoint()  # a signal arrived while the last node was being built
            _spin_until_done(ex, finishing[0].finished if finishing else None, None if waker else 0.5)
            if finishing:
                rc = int(getattr(finishing[0], "exit_code", 0) or 0)
        except (KeyboardInterrupt, ExternalShutdownException, Shutdown):
            pass
        except StartupError as exc:
            print(f"{title.split(':')[0] or 'pcr_ros'}: error: {exc}", file=sys.stderr)
            rc = 2
        except Exception:
            if not (initialised and not rclpy.ok()):
                raise
            # rclpy's own signal handler shut the context down under a node being built (RCLError)
    except Shutdown:
        pass
    finally:
        _set_spinning(False)
        if in_main:
            _ignore_signals()
        GC.stop()
        if waker is not None:
            waker.close()
        for node in reversed(nodes):
            try:
                close = getattr(node, "close", None)
                if close is not None:
                    rc = max(rc, int(close() or 0))
            except Exception as exc:  # a close() failure is reported, never a traceback at exit
                print(f"{title.split(':')[0] or 'pcr_ros'}: error while closing: {exc}", file=sys.stderr)
                rc = rc or 1
            try:
                node.destroy_node()
            except Exception:  # shutting down: nothing useful left to do with it
                pass
        try:
            import rclpy

            rclpy.try_shutdown()
        except Exception:
            pass
        if in_main:
            # until the process ends (or the next run_nodes of bringup --demo) signals are ignored:
            # Python's finalisation would restore SIG_DFL for a handler, not for SIG_IGN
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
    return rc


def _spin_until_done(executor, future=None, timeout_sec: float | None = 0.5) -> None:
    """Spin until ``future`` is done (a node's job: the trajectory's last cycle), a signal came or the
    context shuts down. ``timeout_sec``: longest wait between two checks (None with a ``_Waker``: a
    wait with a timeout creates an rcl timer each time). Not ``Executor.spin_until_future_complete``:
    in Jazzy's rclpy each of its wake-ups adds one more done-callback to the future (ros2/rclpy#1374):
    an endless run's memory grows with every message (found by scripts/soak.sh)."""
    while not _signalled and executor.context.ok() and not (future is not None and future.done()):
        executor.spin_once(timeout_sec=timeout_sec)  # returns after each callback: a finishing one ends it


class _Waker:
    """Wakes the executor when a signal arrives, so that ``_spin_until_done`` sees the flag.

    A Python signal handler runs only when the main thread leaves ``rcl_wait``; rclpy's own handler,
    which would wake it, also shuts the context down under the nodes. Instead the interpreter writes
    each signal to a pipe (``signal.set_wakeup_fd``) and a thread reading it triggers a guard condition
    of the first node (a callback that does nothing: the executor returns from ``spin_once``). Costs
    nothing per message."""

    def __init__(self, node):
        import threading

        self._guard = node.create_guard_condition(lambda: None)
        self._r, self._w = os.pipe()
        os.set_blocking(self._w, False)
        self._previous = signal.set_wakeup_fd(self._w, warn_on_full_buffer=False)
        self._thread = threading.Thread(target=self._run, name="pcr_signal_waker", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            try:
                if not os.read(self._r, 64):
                    return  # close(): the write end is closed
                self._guard.trigger()
            except Exception:  # the pipe or the guard condition is gone: shutting down
                return

    def close(self) -> None:
        signal.set_wakeup_fd(self._previous)
        os.close(self._w)
        self._thread.join(timeout=1.0)
        os.close(self._r)


def _in_main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()
