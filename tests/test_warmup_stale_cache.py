"""pcr warmup removes the numba caches a source change invalidates: numba checks only the file of the
kernel it loads, while a kernel's compiled code contains the kernels it calls from other modules."""

from __future__ import annotations

import json

from pcr_core import warmup


def _package(root):
    """A package ``pcr_core`` (the name the import scan keys on) of four modules and their caches:
    c imports b (relative), b imports a (absolute), d imports nothing of it, sub/e imports a."""
    pkg = root / "pcr_core"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    return 1\n")
    (pkg / "b.py").write_text("from pcr_core.a import f\n")
    (pkg / "c.py").write_text("from .b import f\n")
    (pkg / "d.py").write_text("import numpy\n")
    (pkg / "sub" / "e.py").write_text("from ..a import f\n")
    for folder, stem in (("", "a"), ("", "b"), ("", "c"), ("", "d"), ("sub", "e")):
        cache = pkg / folder / "__pycache__"
        cache.mkdir(exist_ok=True)
        for suffix in ("nbi", "1.nbc"):
            (cache / f"{stem}.kernel-1.py311.{suffix}").write_text("")
    return pkg


def _stems(files):
    return sorted({f.name.split(".", 1)[0] for f in files})


def test_a_changed_module_invalidates_its_importers_caches(tmp_path):
    pkg = _package(tmp_path)
    recorded = warmup.source_hashes(pkg)
    assert warmup.stale_cache_files(recorded, pkg) == []
    (pkg / "a.py").write_text("def f():\n    return 2\n")
    assert _stems(warmup.stale_cache_files(recorded, pkg)) == ["a", "b", "c", "e"]
    recorded = warmup.source_hashes(pkg)
    (pkg / "d.py").write_text("import numpy as np\n")
    assert _stems(warmup.stale_cache_files(recorded, pkg)) == ["d"]


def test_unknown_sources_invalidate_every_cache(tmp_path):
    pkg = _package(tmp_path)
    assert _stems(warmup.stale_cache_files(None, pkg)) == ["a", "b", "c", "d", "e"]


def test_the_stamp_records_the_sources_and_a_change_removes_the_stale_caches(tmp_path, monkeypatch):
    """compile_kernels_fresh after a source change removes only the stale caches, then compiles."""
    pkg = _package(tmp_path)
    stamp = tmp_path / "stamp"
    monkeypatch.setattr(warmup, "stamp_path", lambda: stamp)
    monkeypatch.setattr(warmup, "PACKAGE_DIR", pkg)
    monkeypatch.setattr(warmup, "kernels_fingerprint", lambda: "fp-" + warmup.source_hashes(pkg)["a.py"])
    monkeypatch.setattr(warmup.stale_cache_files, "__defaults__", (pkg,))
    monkeypatch.setattr(warmup.source_hashes, "__defaults__", (pkg,))
    compiled = []

    def compile_kernels(progress=None):  # the stamp as compile_kernels writes it, no numba
        compiled.append(1)
        stamp.write_text(f"{warmup.kernels_fingerprint()}\n{json.dumps(warmup.source_hashes())}\n")
        return {}

    monkeypatch.setattr(warmup, "compile_kernels", compile_kernels)
    assert warmup.needs_compile() and warmup.recorded_sources() is None
    compile_kernels()  # a compile before this change, caches in place
    assert warmup.recorded_sources() == warmup.source_hashes(pkg) and not warmup.needs_compile()
    (pkg / "a.py").write_text("def f():\n    return 3\n")
    assert warmup.needs_compile()
    logs = []
    warmup.compile_kernels_fresh(logs.append)
    left = _stems(p for p in pkg.rglob("__pycache__/*") if p.suffix in (".nbi", ".nbc"))
    assert left == ["d"] and len(compiled) == 2
    assert "removed 8 cached kernels" in logs[0], logs


def test_no_stamp_or_a_foreign_numba_cache_removes_nothing(tmp_path, monkeypatch):
    """Without a stamp (never compiled here) or with NUMBA_CACHE_DIR (numba caches elsewhere) nothing
    is removed; an older version's stamp (no sources line) removes every cache file."""
    pkg = _package(tmp_path)
    stamp = tmp_path / "stamp"
    monkeypatch.setattr(warmup, "stamp_path", lambda: stamp)
    monkeypatch.setattr(warmup.stale_cache_files, "__defaults__", (pkg,))
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    assert warmup.remove_stale_caches() == 0
    stamp.write_text("an-older-fingerprint\n")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    assert warmup.remove_stale_caches() == 0
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    assert warmup.remove_stale_caches() == 10
    assert not list(pkg.rglob("__pycache__/*.nb?"))


NESTED = '''
import a
from b import c
class K:
    import d
    def f(self):
        from .e import g
        if x:
            import h
        elif y:
            import i
        else:
            import j
        for _ in z:
            import k
        else:
            import l
        while w:
            import m
        with ctx() as v:
            import n
        try:
            import o
        except ImportError:
            import p
        else:
            import q
        finally:
            import r
        match v:
            case 1:
                import s
        return lambda: __import__("not_a_statement")
'''


def _walked(tree):
    import ast

    return sorted(id(n) for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom)))


def test_the_import_scan_finds_every_import_statement():
    """The statement-only scan behind the kernels' fingerprint and the stale caches finds exactly the
    import statements a walk of every node finds: in each block kind, and in every module of pcr_core."""
    import ast

    tree = ast.parse(NESTED)
    assert sorted(id(n) for n in warmup._import_statements(tree)) == _walked(tree)
    assert len(_walked(tree)) == 16
    found = 0
    for path in sorted(warmup.PACKAGE_DIR.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        assert sorted(id(n) for n in warmup._import_statements(tree)) == _walked(tree), path
        found += len(_walked(tree))
    assert found > 100
