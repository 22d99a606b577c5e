"""Running the ``pcr`` command line in the tests (not a test module).

:func:`pcr_inline` calls the CLI's entry function ``main(argv)`` in this process and returns what a
subprocess run would: the exit code, stdout and stderr. It is for the tests about the CLI's behaviour
(exit codes, messages, the files left behind): the command's modules are already imported and its
kernels loaded, so a call costs no interpreter start-up. What a fresh process would print is put in
its stdout and stderr too: Python's warnings (filtered as an interpreter's defaults do), log records
of level WARNING and above (as logging's last-resort handler prints them), whatever compiled code
writes to the file descriptors 1 and 2; an exception out of ``main`` becomes its traceback on stderr
and exit code 1, as in a process.

:func:`pcr_process` runs the installed ``pcr`` console script in a fresh process: for the tests
about the process itself (its exit status, signals, pipes, what it imports at start-up).
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import shutil
import subprocess
import sys
import sysconfig
import traceback
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: the categories a Python interpreter ignores by default (outside ``__main__``)
_IGNORED_BY_DEFAULT = (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning)


def pcr_inline(*args, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    """``pcr ARGS`` through ``pcr_core.cli.main.main`` in this process, in ``cwd`` (the folder the
    subprocess runs used); a CompletedProcess with ``returncode``, ``stdout`` and ``stderr`` (text)."""
    from pcr_core.cli.main import main

    return run_inline(main, "pcr", *args, cwd=cwd)


def run_inline(main, name: str, *args, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    """``main(argv)`` of the command-line program ``name`` in this process, as :func:`pcr_inline`."""
    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    handler = logging.StreamHandler(err)
    handler.setLevel(logging.WARNING)
    root = logging.getLogger()
    here = os.getcwd()

    def show(message, category, filename, lineno, file=None, line=None):
        err.write(warnings.formatwarning(message, category, filename, lineno, line))

    with (
        _fd_output(1) as c_out,
        _fd_output(2) as c_err,
        warnings.catch_warnings(),
        contextlib.redirect_stdout(out),
        contextlib.redirect_stderr(err),
    ):
        warnings.resetwarnings()
        warnings.simplefilter("default")
        for category in _IGNORED_BY_DEFAULT:
            warnings.simplefilter("ignore", category)
        warnings.showwarning = show
        root.addHandler(handler)
        os.chdir(cwd)
        try:
            rc = main(argv)
        except SystemExit as exc:  # argparse (--help, --version, a usage error)
            code = exc.code
            if code is None or isinstance(code, int):
                rc = code or 0
            else:
                print(code, file=sys.stderr)
                rc = 1
        except Exception:  # as the interpreter does with an uncaught exception
            traceback.print_exc()
            rc = 1
        finally:
            os.chdir(here)
            root.removeHandler(handler)
    # what compiled code wrote to the file descriptors (rcl's log lines, C libraries), after Python's
    return subprocess.CompletedProcess(
        [name, *argv], rc, out.getvalue() + c_out.text, err.getvalue() + c_err.text
    )


@contextlib.contextmanager
def _fd_output(fd: int):
    """File descriptor ``fd`` pointed at a temporary file for the block; its content (text) is in the
    yielded object's ``text`` afterwards."""
    import tempfile
    from types import SimpleNamespace

    written = SimpleNamespace(text="")
    saved = os.dup(fd)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), fd)
        try:
            yield written
        finally:
            os.dup2(saved, fd)
            os.close(saved)
            tmp.seek(0)
            written.text = tmp.read().decode(errors="replace")


def console_script() -> list[str]:
    """argv of the installed ``pcr`` console script: beside this interpreter (a venv's bin), else on
    PATH (a colcon install); else this interpreter running the entry point the script runs."""
    path = os.pathsep.join([sysconfig.get_path("scripts"), os.environ.get("PATH", "")])
    found = shutil.which("pcr", path=path)
    if found:
        return [found]
    return [sys.executable, "-c", "import sys; from pcr_core.cli.main import main; sys.exit(main())"]


def pcr_process(*args, timeout: float = 600, cwd: Path = ROOT, **kw) -> subprocess.CompletedProcess:
    """``pcr ARGS`` as the installed console script in a fresh process (text output captured)."""
    return subprocess.run(
        [*console_script(), *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        **kw,
    )


@contextlib.contextmanager
def environment(**values):
    """os.environ with ``values`` set for the block (the environment a subprocess would be given),
    restored afterwards."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update({k: str(v) for k, v in values.items()})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
