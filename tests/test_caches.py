"""Caches that take care of themselves: the in-process caches are emptied by one public call,
the compile cache keeps its newest libraries up to a size and touches no other file, and a
change to the source that builds a library changes its key by itself."""

from __future__ import annotations

import os
import shutil
import threading
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import gaussopt
from gaussopt.model import cache, compiled
from gaussopt.model.cache import get_model, process_cache

PACKAGE = Path(gaussopt.__file__).resolve().parent


def test_clear_caches_empties_every_registered_cache():
    mine = process_cache("tests.caches.example")
    mine["a"] = 1
    assert process_cache("tests.caches.example") is mine
    get_model()  # fills the models' cache
    compiled.source_key()  # fills the source digest
    assert "model.models" in cache.cache_names() and "model.compiled.source_key" in cache.cache_names()
    assert any(process_cache(name) for name in cache.cache_names())
    gaussopt.clear_caches()
    assert all(not process_cache(name) for name in cache.cache_names())
    assert mine == {}
    # the caches fill again on use
    assert get_model() is get_model() and compiled.source_key() == compiled.source_key()


def _library(folder: Path, name: str, size: int, age: float) -> Path:
    path = folder / name
    path.write_bytes(b"\0" * size)
    t = time.time() - age
    os.utime(path, (t, t))
    return path


def _foreign(folder: Path) -> list[Path]:
    """Files in the cache folder that gaussopt did not write (some of them old and large)."""
    names = ["notes.txt", "libother.so", "gaussopt_step2-k12345.so", "gaussopt_step2-kXYZ0123456789abcd.so",
             "gaussopt step2-k0123456789abcdef.so", "gaussopt_step2-k0123456789abcdef.so.bak", "data.tmp"]
    return [_library(folder, n, 400_000, 1e6) for n in names]


def test_pruning_keeps_the_newest_up_to_the_budget_and_no_foreign_file(tmp_path):
    kb = 100_000
    libs = [_library(tmp_path, f"gaussopt_step{k}-k{k:016x}.so", kb, 100.0 * k) for k in range(6)]
    libs.append(_library(tmp_path, "gaussopt_report2-0123456789abcdef.so", kb, 650.0))  # keyed by its C
    foreign = _foreign(tmp_path)
    (tmp_path / "sub").mkdir()
    partial_old = _library(tmp_path, "gaussopt_step2-k0123456789abcdef.4242.tmp", kb, 2 * compiled.PARTIAL_AGE)
    partial_new = _library(tmp_path, "gaussopt_step2-k0123456789abcdef.4243.tmp", kb, 1.0)
    removed = compiled.prune_cache(tmp_path, budget_mb=0.35)
    # newest first: 3 of 100 kB fit in 0.35 MB; the 4 older libraries go
    assert sorted(removed) == sorted(libs[3:] + [partial_old])
    assert all(p.exists() for p in libs[:3] + foreign + [partial_new]) and (tmp_path / "sub").is_dir()
    assert compiled.prune_cache(tmp_path, budget_mb=0.35) == []
    # a budget of no size removes every library but those kept; inf removes none
    assert compiled.prune_cache(tmp_path, budget_mb=float("inf")) == []
    assert sorted(compiled.prune_cache(tmp_path, budget_mb=0, keep=[libs[2]])) == sorted(libs[:2])
    assert libs[2].exists() and all(p.exists() for p in foreign + [partial_new])


def test_pruning_never_removes_a_library_in_use(tmp_path, monkeypatch):
    """A library this process loaded stays, however old, even when the budget is 0."""
    monkeypatch.setenv("GAUSSOPT_CACHE_DIR", str(tmp_path))
    x = ca.SX.sym("x", 2)
    fn = ca.Function("cache_test_cube", [x], [x**3])
    lib = compiled.compiled([fn], "cache_test_cube")
    built = list(tmp_path.glob("cache_test_cube-*.so"))
    if not built:  # no C compiler (or GAUSSOPT_JIT=0): the virtual machine, nothing on disk
        assert lib["cache_test_cube"] is fn
        return
    assert len(built) == 1
    old = _library(tmp_path, "cache_test_other-k0123456789abcdef.so", 1000, 0.0)
    os.utime(built[0], (time.time() - 1e6, time.time() - 1e6))  # the oldest
    assert compiled.prune_cache(tmp_path, budget_mb=0) == [old]
    assert built[0].exists()
    assert np.allclose(np.array(lib["cache_test_cube"]([2.0, -1.0])).ravel(), [8.0, -1.0])


def test_writing_a_library_prunes_the_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("GAUSSOPT_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("GAUSSOPT_CACHE_MAX_MB", "0.15")
    stale = [_library(tmp_path, f"gaussopt_step{k}-k{k:016x}.so", 100_000, 1000.0 + k) for k in range(4)]
    foreign = _foreign(tmp_path)
    x = ca.SX.sym("x")
    compiled.compiled([ca.Function("cache_test_sq", [x], [x * x])], "cache_test_sq")
    if not compiled.jit_enabled() or not list(tmp_path.glob("cache_test_sq-*.so")):
        return  # nothing written, nothing pruned
    # the new library (about 16 kB) and the newest stale one fit in 0.15 MB
    assert stale[0].exists() and not any(p.exists() for p in stale[1:])
    assert all(p.exists() for p in foreign)


def test_two_processes_pruning_at_once(tmp_path):
    """Pruners racing on one folder (threads: the lock is per open file) remove each library
    at most once, and leave the folder as one pruner does."""
    libs = [_library(tmp_path, f"gaussopt_step{k}-k{k:016x}.so", 50_000, 10.0 * k) for k in range(40)]
    foreign = _foreign(tmp_path)
    out: list = []
    errors: list = []

    def prune():
        try:
            out.append(compiled.prune_cache(tmp_path, budget_mb=0.5))
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=prune) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    removed = [p for r in out for p in r]
    assert len(removed) == len(set(removed))
    assert [p for p in libs if p.exists()] == libs[:10] and sorted(removed) == sorted(libs[10:])
    assert all(p.exists() for p in foreign)


def test_the_budget_comes_from_the_environment(monkeypatch):
    monkeypatch.delenv("GAUSSOPT_CACHE_MAX_MB", raising=False)
    assert compiled.cache_budget() == compiled.DEFAULT_BUDGET_MB == 200.0
    monkeypatch.setenv("GAUSSOPT_CACHE_MAX_MB", "12.5")
    assert compiled.cache_budget() == 12.5
    monkeypatch.setenv("GAUSSOPT_CACHE_MAX_MB", "inf")
    assert compiled.cache_budget() == float("inf")
    for bad in ("-1", "lots", "nan"):
        monkeypatch.setenv("GAUSSOPT_CACHE_MAX_MB", bad)
        with pytest.raises(ValueError, match="GAUSSOPT_CACHE_MAX_MB"):
            compiled.cache_budget()


def _copy_sources(root: Path) -> Path:
    for rel in compiled.SOURCES:
        src = PACKAGE / rel
        if src.is_dir():
            shutil.copytree(src, root / rel, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, root / rel)
    return root


def test_a_source_change_gives_a_new_key_whatever_the_text(tmp_path):
    root = _copy_sources(tmp_path / "pkg")
    builder = tmp_path / "builder.py"
    builder.write_text("def build():\n    return []\n")
    scope: dict = {}
    exec(compile(builder.read_text(), str(builder), "exec"), scope)
    build = scope["build"]

    key = compiled.by_source_key("kind 2", build, root)
    assert key is not None and key == compiled.by_source_key("kind 2", build, root)
    assert compiled.by_source_key("kind 2p", build, root) != key  # the text still tells kinds apart
    assert compiled.source_key(root) == compiled.source_key()  # a faithful copy: the package's key

    # an edit to a module of the model stage, the same text
    graph = root / "model" / "graph.py"
    graph.write_text(graph.read_text() + "\n# an edit\n")
    edited = compiled.by_source_key("kind 2", build, root)
    assert edited != key and compiled.source_key(root) != compiled.source_key()
    # a new module in a source folder
    (root / "simulation" / "extra.py").write_text("X = 1\n")
    added = compiled.by_source_key("kind 2", build, root)
    assert added not in (key, edited)
    # an edit to the module that defines build (wherever it is)
    builder.write_text(builder.read_text() + "# an edit\n")
    assert compiled.by_source_key("kind 2", build, root) not in (key, edited, added)
    # unreadable sources: no key (the Functions are then keyed by their serialisation)
    assert compiled.by_source_key("kind 2", build, tmp_path / "missing") is None
