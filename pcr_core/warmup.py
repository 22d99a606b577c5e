"""Compile the numba kernels ahead of the first real run (``pcr warmup``), and tell when a process has to.

numba compiles each ``@njit(cache=True)`` kernel on its first call and caches the machine code in the
``__pycache__`` beside the source; the first process after an install or a source change therefore
spends minutes compiling. ``pcr warmup`` (run by ``./run.sh setup`` and after a colcon build) does it
once; :func:`ensure_compiled` lets a node log a line and compile *before* it starts ROS, so that
Ctrl-C is honoured meanwhile.
"""

from __future__ import annotations

import ast
import hashlib
import itertools
import json
import re
import time
from pathlib import Path
from typing import Callable

PACKAGE_DIR = Path(__file__).resolve().parent


def kernel_sources() -> list[Path]:
    """The pcr_core modules that define numba kernels."""
    return sorted(
        p
        for p in PACKAGE_DIR.rglob("*.py")
        if re.search(r"^@njit", p.read_text(encoding="utf-8"), re.MULTILINE)
    )


def kernels_fingerprint() -> str:
    """What the compiled code depends on: the kernel sources and the modules they import (a kernel
    freezes the globals it reads, e.g. newton.py's constants), numba and the interpreter."""
    import sys
    from importlib.metadata import version

    h = hashlib.sha256(f"{version('numba')} {sys.version}".encode())
    sources = kernel_sources()
    deps = {PACKAGE_DIR / rel for path in sources for rel in _imported(path, PACKAGE_DIR)}
    for path in sorted(set(sources) | deps):
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def stamp_path() -> Path:
    """Where ``pcr warmup`` notes the fingerprint it compiled (beside numba's cache when writable;
    env PCR_WARMUP_STAMP overrides)."""
    import os
    import tempfile

    if os.environ.get("PCR_WARMUP_STAMP"):
        return Path(os.environ["PCR_WARMUP_STAMP"])
    cache = PACKAGE_DIR / "__pycache__"
    if os.access(cache if cache.exists() else PACKAGE_DIR, os.W_OK):
        return cache / "pcr_warmup.stamp"
    return Path(tempfile.gettempdir()) / f"pcr_warmup_{os.getuid()}.stamp"


def source_hashes(root: Path = PACKAGE_DIR) -> dict[str, str]:
    """sha256 (16 hex digits) of every module under ``root``, by path relative to it."""
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()[:16]
        for p in sorted(root.rglob("*.py"))
        if "__pycache__" not in p.parts
    }


def _imported(path: Path, root: Path) -> set[str]:
    """The modules of the package at ``root`` that the module at ``path`` imports (paths relative
    to ``root``)."""
    try:
        tree = ast.parse(path.read_text(encoding="utf-8"))
    except (OSError, SyntaxError, ValueError):
        return set()
    package = path.relative_to(root).parent.parts
    names = []
    for node in _import_statements(tree):
        if isinstance(node, ast.Import):
            names += [a.name.split(".")[1:] for a in node.names if a.name.split(".")[0] == root.name]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(package[: len(package) - node.level + 1]) + (node.module or "").split(".")
            elif (node.module or "").split(".")[0] == root.name:
                base = node.module.split(".")[1:]
            else:
                continue
            base = [b for b in base if b]
            names.append(base)
            names += [base + [a.name] for a in node.names]  # `from pcr_core.learning import kernels`
    found = set()
    for parts in names:
        candidates = [Path(*parts, "__init__.py")] + ([Path(*parts).with_suffix(".py")] if parts else [])
        found |= {rel.as_posix() for rel in candidates if (root / rel).is_file()}
    return found


#: the fields of a statement that hold statements (bodies, branches, handlers, match cases)
_BLOCK_FIELDS = ("body", "orelse", "finalbody", "handlers", "cases")


def _import_statements(tree: ast.AST):
    """Every ``import`` / ``from ... import`` statement in ``tree``, at any depth (functions, classes,
    branches, handlers, match cases). Only the blocks are followed: no expression holds a statement,
    so the expressions (most of a module's nodes) are not walked."""
    todo = [tree]
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
            continue
        for field in _BLOCK_FIELDS:
            block = getattr(node, field, None)
            if isinstance(block, list):
                todo.extend(block)


def stale_cache_files(recorded: dict | None, root: Path = PACKAGE_DIR) -> list[Path]:
    """numba cache files that numba itself would wrongly reuse: those of every module that changed
    since ``recorded`` (:func:`source_hashes` at the last compile) and of every module importing one,
    directly or not. numba checks only the source file of the kernel it loads, while a kernel's
    compiled code contains the kernels it calls from other modules. ``recorded`` None (unknown):
    every cache file under ``root``."""
    files = sorted(p for pattern in ("*.nbi", "*.nbc") for p in root.rglob(f"__pycache__/{pattern}"))
    if recorded is None:
        return files
    now = source_hashes(root)
    stale = {k for k, v in now.items() if recorded.get(k) != v} | (set(recorded) - set(now))
    importers: dict[str, set] = {}
    for rel in now:
        for dep in _imported(root / rel, root):
            importers.setdefault(dep, set()).add(rel)
    todo = list(stale)
    while todo:
        for rel in importers.get(todo.pop(), ()):
            if rel not in stale:
                stale.add(rel)
                todo.append(rel)
    keys = {((Path(rel).parent / "__pycache__").as_posix(), Path(rel).stem) for rel in stale}
    return [f for f in files if (f.parent.relative_to(root).as_posix(), f.name.split(".", 1)[0]) in keys]


def recorded_sources() -> dict | None:
    """The module hashes the last ``pcr warmup`` compiled (its stamp's second line), None if unknown."""
    try:
        lines = stamp_path().read_text().splitlines()
        return json.loads(lines[1]) if len(lines) > 1 else None
    except (OSError, ValueError):
        return None


def remove_stale_caches(progress: Callable[[str], None] | None = None) -> int:
    """Before a compile: remove the :func:`stale_cache_files` of the recorded sources; their count.
    Nothing is removed without a stamp (never compiled here: nothing to compare) or with numba's cache
    elsewhere (``NUMBA_CACHE_DIR``); a stamp without the sources (an older version's) removes every
    cache file of the package."""
    import os

    if os.environ.get("NUMBA_CACHE_DIR") or not stamp_path().is_file():
        return 0
    files = stale_cache_files(recorded_sources())
    for f in files:
        try:
            f.unlink()
        except OSError:
            pass
    if files and progress:
        progress(
            f"removed {len(files)} cached kernels of changed modules and of the modules importing them "
            "(numba checks only a kernel's own source file)"
        )
    return len(files)


def needs_compile() -> bool:
    """True if the kernels have not been compiled since the sources (or numba) last changed."""
    try:
        return stamp_path().read_text().split("\n", 1)[0].strip() != kernels_fingerprint()
    except OSError:
        return True


#: the progress steps of compile_kernels (its say() calls: two presets, then five more)
_STEPS = 7


def compile_kernels(progress: Callable[[str], None] | None = None) -> dict:
    """Run every kernel once (single and batched solves of both presets, the physics inverse, the
    ANN's inference) so that numba compiles and caches them. Returns timings, s."""
    import numpy as np

    from pcr_core.closed_chain import ParallelRobot
    from pcr_core.rod import PARALLEL_MIN_RODS

    t0 = time.perf_counter()
    steps = itertools.count(1)

    def say(msg: str) -> None:  # "[step/steps, elapsed s] what compiles now": a compile is silent for minutes
        if progress is not None:  # a miscounted _STEPS shows in the text, never stops the compile
            k = next(steps)
            progress(f"[{k}/{max(k, _STEPS)}, {time.perf_counter() - t0:.0f} s] {msg}")

    times = {}
    for preset in ("accurate", "paper"):
        t = time.perf_counter()
        say(f"statics kernels ({preset})")
        robot = ParallelRobot.from_preset(preset)
        T = np.full(9, 2.0)
        eq = robot.solve(T)
        robot.sensitivity(eq)  # serial residual kernel
        robot.retract(eq.state[None], np.zeros((1, robot.nx)), np.ones(1))
        robot.solve_batch(np.tile(T, (2, 1)))  # serial batch kernel
        many = np.tile(T, (PARALLEL_MIN_RODS // 3 + 1, 1))
        batch = robot.solve_batch(many)  # parallel batch kernel
        robot.residual(batch.states, many)  # parallel residual kernel
        times[f"statics_{preset}_s"] = time.perf_counter() - t
    say("statics kernels (a four-leg, two-tendon robot with a tendon gain and bias)")
    from pcr_core.config import RobotConfig

    t = time.perf_counter()
    legs = [
        {"tendons": [{"angle_deg": 90, "tension_gain": 0.9, "tension_bias": 0.1}, {"angle_deg": 270}]}
    ] * 4
    general = ParallelRobot(RobotConfig.from_dict({"preset": "paper", "legs": legs}))
    eq = general.solve(np.full(general.n_tensions, 2.0))
    general.sensitivity(eq)
    general.solve_batch(np.full((2, general.n_tensions), 2.0))
    times["statics_general_s"] = time.perf_counter() - t
    say("single rod")
    from pcr_core.rod import Rod

    rod = Rod()
    rod.solve(np.ones(rod.model.offsets.shape[0]))
    t = time.perf_counter()
    say("physics inverse")
    robot = ParallelRobot.from_preset("accurate")
    res = robot.inverse(robot.rest_position - np.array([0.0, 0.0, 0.003]))
    res = robot.inverse(res.target + np.array([1e-4, 0.0, 0.0]), guess=res)  # tracking kernel
    robot.inverse(res.position, orientation=res.rotation, guess=res)  # pose tracking
    times["inverse_s"] = time.perf_counter() - t
    t = time.perf_counter()
    say("ANN inference")
    from pcr_core.learning.model import InverseModel

    model = InverseModel.load()
    centre = 0.5 * (model.domain.lo + model.domain.hi)
    model.predict(centre)
    model.predict(np.tile(centre, (4, 1)))
    times["ann_s"] = time.perf_counter() - t
    t = time.perf_counter()
    say("inverse_node's paths (every mode: points, poses, tracking, jumps)")
    from pcr_core.inverse_modes import INVERSE_MODES, InverseSolver

    InverseSolver("ann", model, max_solve_time=0.1).warm_up(centre, INVERSE_MODES)
    times["inverse_modes_s"] = time.perf_counter() - t
    times["total_s"] = time.perf_counter() - t0
    try:
        path = stamp_path()
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(kernels_fingerprint() + "\n" + json.dumps(source_hashes()) + "\n")
    except OSError:  # read-only install: compiles again next time, still correct
        pass
    return times


def ensure_compiled(log: Callable[[str], None]) -> bool:
    """Compile the kernels now if any is uncached, saying so through ``log``; True if it compiled.

    Call it before the ROS client library is initialised (its signal handler would swallow Ctrl-C during
    the compile).
    """
    if not needs_compile():
        return False
    log(
        "compiling the numba kernels (first start after an install or a source change; "
        "takes minutes on 2 cores, cached afterwards; `pcr warmup` does it ahead) ..."
    )
    t = time.perf_counter()
    compile_kernels_fresh(log)
    log(f"kernels compiled in {time.perf_counter() - t:.0f} s")
    return True


def cache_files() -> list[Path]:
    """numba's cache files of pcr_core (index ``.nbi`` and code ``.nbc``, in each ``__pycache__``)."""
    return sorted(p for pattern in ("*.nbi", "*.nbc") for p in PACKAGE_DIR.rglob(f"__pycache__/{pattern}"))


def _from_numba_cache(exc: BaseException) -> bool:
    tb = exc.__traceback__
    while tb is not None:
        if tb.tb_frame.f_code.co_filename.replace("\\", "/").endswith("numba/core/caching.py"):
            return True
        tb = tb.tb_next
    return False


def _interrupted(exc: BaseException) -> bool:
    """A signal's exception (KeyboardInterrupt, SystemExit, a node's Shutdown) among the causes of
    ``exc``: raised inside an import that numba's cache load ran, Ctrl-C comes out as an ImportError."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if not isinstance(exc, Exception):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def compile_kernels_fresh(progress: Callable[[str], None] | None = None) -> dict:
    """:func:`compile_kernels`; if numba fails to load a cached kernel (a module it refers to was
    renamed or moved since it was cached: its cache index stays valid while its own source is
    unchanged), remove pcr_core's numba cache files, say so, and compile once more. A failure that
    a signal caused is raised as it is: the cache stays. When the sources changed since the last
    compile, the cached kernels they invalidate are removed first (:func:`remove_stale_caches`)."""
    if needs_compile():
        remove_stale_caches(progress)
    try:
        return compile_kernels(progress)
    except (ImportError, AttributeError, EOFError, ValueError) as exc:
        if not _from_numba_cache(exc) or _interrupted(exc):
            raise
        files = cache_files()
        for f in files:
            f.unlink(missing_ok=True)
        if progress:
            progress(
                f"a cached kernel refers to code that moved ({type(exc).__name__}: {exc}); "
                f"removed {len(files)} stale numba cache files, compiling again"
            )
        return compile_kernels(progress)


# ------------------------------------------------------------------ after start-up: nothing compiles
def dispatchers(prefix: str = "pcr_core") -> list:
    """Every numba dispatcher (``@njit`` function) alive in this process whose Python function is
    defined in a module named ``prefix`` or ``prefix.*`` (also those built in closures, not only
    module attributes). Objects in gc's permanent generation (``gc.freeze()``, as the nodes freeze
    their start-up heap) are not listed by ``gc.get_objects()``: they are unfrozen for the walk and
    frozen again with what is alive now."""
    import gc

    from numba.core.dispatcher import Dispatcher

    frozen = gc.get_freeze_count()
    if frozen:
        gc.unfreeze()
    try:
        found = []
        for obj in gc.get_objects():
            if issubclass(type(obj), Dispatcher):  # type(): a dead weakproxy would raise on isinstance
                module = getattr(obj.py_func, "__module__", "") or ""
                if module == prefix or module.startswith(prefix + "."):
                    found.append(obj)
    finally:
        if frozen:
            gc.freeze()
    return found


def _kernel_name(dispatcher) -> str:
    f = dispatcher.py_func
    return f"{f.__module__}.{f.__qualname__}"


class LateWork:
    """What a process compiles or imports after its start-up (nodes built and warmed up).

    :meth:`arm` (just before spinning): every compiled dispatcher of ``prefix`` gets numba's
    ``disable_compile()``, so a call that would need a new specialisation raises at once (TypeError
    "No matching definition ...") instead of compiling in the caller for seconds; a
    ``numba:compile`` event listener counts any compile that still happens (a dispatcher not yet
    compiled at start-up, or one outside ``prefix``), and the names in ``sys.modules`` are noted, so
    that :meth:`stats` counts the modules imported since. :meth:`disarm` undoes it all.
    """

    def __init__(self):
        self.compiles = []  # "module.function(arg types)" of each compile after arm, in order
        self.disabled = []  # dispatchers whose compilation arm() disabled
        self._modules = None  # names in sys.modules at arm()
        self._listener = None
        self._uncompiled = []  # dispatchers without any specialisation at arm()

    @property
    def armed(self) -> bool:
        return self._modules is not None

    def arm(self, prefix: str = "pcr_core") -> int:
        """Disable late compilation and start counting; returns the number of dispatchers disabled
        (those never compiled cannot be disabled: their first compile is counted instead)."""
        import sys

        from numba.core import event

        self.disarm()
        self.compiles = []
        found = dispatchers(prefix)
        self.disabled = [d for d in found if d.signatures]
        for d in self.disabled:
            d.disable_compile()
        # never called at start-up (kernels called only from other kernels, or forgotten): a first
        # call may load it from numba's cache, which fires no compile event: counted by its signatures
        self._uncompiled = [d for d in found if not d.signatures]
        watch = self

        class _OnCompile(event.Listener):
            def on_start(self, ev):
                data = ev.data or {}
                d = data.get("dispatcher")
                name = _kernel_name(d) if d is not None else "?"
                args = ", ".join(str(a) for a in data.get("args", ()))
                watch.compiles.append(f"{name}({args})")

            def on_end(self, ev):
                pass

        self._listener = _OnCompile()
        event.register("numba:compile", self._listener)
        self._modules = set(sys.modules)
        return len(self.disabled)

    def disarm(self) -> None:
        """Compilation allowed again, listener removed (tests; a second run_nodes in one process)."""
        from numba.core import event

        for d in self.disabled:
            d.disable_compile(False)
        self.disabled, self._uncompiled = [], []
        if self._listener is not None:
            event.unregister("numba:compile", self._listener)
            self._listener = None
        self._modules = None

    def late_imports(self) -> list[str]:
        """Modules imported since :meth:`arm`, in import order."""
        import sys

        if self._modules is None:
            return []
        return [name for name in list(sys.modules) if name not in self._modules]

    def late_compiles(self) -> list[str]:
        """Kernel specialisations made since :meth:`arm`: compiled (in order), then those of
        dispatchers uncompiled at arm() loaded from numba's cache."""
        compiled = {c.split("(")[0] for c in self.compiles}
        loaded = [
            f"{_kernel_name(d)} (cache load)"
            for d in self._uncompiled
            if d.signatures and _kernel_name(d) not in compiled
        ]
        return self.compiles + loaded

    def first(self) -> str:
        """The first late compile or import ('' if none), for a warning."""
        compiles = self.late_compiles()
        if compiles:
            return f"compile of {compiles[0]}"
        imports = self.late_imports()
        return f"import of {imports[0]}" if imports else ""

    def stats(self) -> dict:
        """``late_compiles`` / ``late_imports`` since :meth:`arm` (0 before it), and the first one."""
        return {
            "late_compiles": len(self.late_compiles()),
            "late_imports": len(self.late_imports()),
            "late_first": self.first() or "none",
        }


#: The process's watch (armed by pcr_ros.runtime.run_nodes once the nodes are up).
LATE = LateWork()
