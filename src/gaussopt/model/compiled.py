"""Compile CasADi Functions to C once and load them from an on-disk cache.

The parameters of the robot are inputs of the model's Functions, so one compiled library
serves every robot: compilation is paid once per model structure (and CasADi version), not
once per run. The cache key is a hash of the generated C source, or, for Functions that
are costly to build (:func:`compiled_by_key`, :func:`compiled_by_source`), of what
determines that source: the source files that build them, so that an edit to the code
makes new keys by itself.

The cache folder is ``$GAUSSOPT_CACHE_DIR``, else ``$XDG_CACHE_HOME/gaussopt``, else
``~/.cache/gaussopt``. Set ``GAUSSOPT_JIT=0`` to use CasADi's virtual machine instead (no C
compiler needed). Without a working C compiler the virtual machine is used as well, with
one warning.

The folder keeps itself to a size: after a new library is written, the least recently
used libraries beyond :data:`DEFAULT_BUDGET_MB` (``$GAUSSOPT_CACHE_MAX_MB`` to change it,
``inf`` to keep everything) are removed (:func:`prune_cache`).
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import shutil
import tempfile
import time
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterable, Iterator

import casadi as ca

from ..problem.files import cache_root
from .cache import process_cache

_WARNED = False

FLAGS = ("-O3", "-fvisibility=hidden", "-DGCC_HASCLASSVISIBILITY")
"""C compiler flags. With hidden visibility (only the Functions' entry points are exported)
the generated helpers (``casadi_copy``, ``casadi_sq``, ...) are called directly or inlined
instead of through the procedure linkage table. Nothing here changes floating-point
semantics (no -ffast-math, no -march), so the library gives the same numbers as CasADi's
virtual machine evaluates them and is portable between machines sharing a cache."""
FALLBACK_FLAGS = ("-O2",)
"""Flags for a compiler that rejects :data:`FLAGS`."""


def cache_dir() -> Path:
    """The folder of the compiled libraries: gaussopt's cache folder
    (:func:`gaussopt.problem.files.cache_root`)."""
    return cache_root()


def _compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return name
    return None


def jit_enabled() -> bool:
    return os.environ.get("GAUSSOPT_JIT", "1") not in ("0", "false", "no", "off")


def compiled_by_key(name: str, key: bytes, names: list[str],
                    build: Callable[[], list[ca.Function]]) -> dict[str, ca.Function]:
    """Like :func:`compiled`, for Functions that are costly to build: ``key`` (bytes that
    determine the generated code, e.g. a serialised base Function and the build's options)
    names the library, so that when it is in the cache the Functions ``names`` are loaded
    from it and ``build`` is not called. Otherwise ``build()`` makes them (with those
    names) and they are compiled as by :func:`compiled`."""
    if jit_enabled() and _compiler() is not None:
        digest = hashlib.sha256(b"by-key\0" + key + ca.__version__.encode() + " ".join(FLAGS).encode())
        target = cache_dir() / f"{name}-k{digest.hexdigest()[:16]}.so"
        if target.exists():
            try:
                return _load(names, target)
            except RuntimeError:
                pass  # unreadable or removed meanwhile: rebuilt below
        out = compiled(build(), name, target=target)
    else:
        out = compiled(build(), name)
    missing = set(names) - set(out)
    if missing:
        raise ValueError(f"compiled_by_key: build() made no Function named {sorted(missing)}")
    return out


SOURCES = ("model", "simulation", "problem/robot.py")
"""The source that builds the model's Functions (relative to the package): every module of
the model stage, of the simulation stage (whose loops, maps and report rows are built from
the model's Functions), and the robot's parameter vector that the graph reads. An edit to
any of them makes new keys: a stale library is never loaded for changed code."""
_SOURCE_KEY: dict = process_cache("model.compiled.source_key")


def source_key(root: Path | None = None) -> bytes | None:
    """A digest of :data:`SOURCES` (the text of every module, in name order), or None when
    they cannot be read (the package is not installed as source files). With CasADi's
    version and the compiler flags it determines the C code of every Function built from
    a model of one kind, without building it (:func:`compiled_by_source`).

    Parameters
    ----------
    root : Path, optional
        The package folder whose sources are read; by default this package's (its digest
        is then computed once per process).
    """
    if root is None and "package" in _SOURCE_KEY:
        return _SOURCE_KEY["package"]
    base = Path(__file__).resolve().parents[1] if root is None else Path(root)
    digest = hashlib.sha256(b"gaussopt sources\0")
    try:
        for rel in SOURCES:
            path = base / rel
            files = sorted(path.glob("*.py")) if path.is_dir() else [path]
            for f in files:
                digest.update(f.relative_to(base).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
        key = digest.digest()
    except OSError:
        key = None
    if root is None:
        _SOURCE_KEY["package"] = key
    return key


def _defining_source(build: Callable) -> bytes:
    """The text of the file that defines ``build`` (empty when it cannot be read)."""
    code = getattr(build, "__code__", None)
    if code is None:
        return b""
    try:
        return Path(code.co_filename).read_bytes()
    except OSError:
        return b""


def by_source_key(text: str, build: Callable, root: Path | None = None) -> bytes | None:
    """The key of :func:`compiled_by_source`: the digest of :data:`SOURCES`
    (:func:`source_key`), the text of the module that defines ``build`` and ``text``; None
    when the sources cannot be read. Any edit to that code changes it, whatever ``text``
    says."""
    src = source_key(root)
    if src is None:
        return None
    return b"by-source\0" + src + hashlib.sha256(_defining_source(build)).digest() + text.encode()


def compiled_by_source(name: str, text: str, names: list[str],
                       build: Callable[[], list[ca.Function]]) -> dict[str, ca.Function]:
    """:func:`compiled_by_key` keyed by the source that builds the Functions
    (:func:`by_source_key`: :data:`SOURCES` and the module that defines ``build``) and by
    ``text``: what the build does that its source does not fix (the model's kind, for
    instance). The source changes the key by itself: ``text`` carries no versions. A
    library in the cache is loaded without calling ``build``, so a process that finds its
    Functions there never builds the model's graph. Without readable source the key is the
    serialised Functions (they are then built every time)."""
    key = by_source_key(text, build)
    if key is None:
        fns = build()
        return compiled_by_key(name, b"".join(f.serialize().encode() for f in fns) + text.encode(),
                               names, lambda: fns)
    return compiled_by_key(name, key, names, build)


def compiled(functions: list[ca.Function], name: str, target: Path | None = None) -> dict[str, ca.Function]:
    """Compiled versions of ``functions`` (by their names), or the originals when JIT is
    disabled or no C compiler works. The library is cached under a hash of its C source
    (or at ``target``)."""
    global _WARNED
    originals = {f.name(): f for f in functions}
    if not jit_enabled():
        return originals
    cc = _compiler()
    if cc is None:
        if not _WARNED:
            warnings.warn("gaussopt: no C compiler found; using CasADi's virtual machine (slower)")
            _WARNED = True
        return originals
    import subprocess  # (only to compile: a process that loads its libraries never needs it)

    try:
        with tempfile.TemporaryDirectory() as tmp:
            cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
            for f in functions:
                cg.add(f)
            cg.generate(tmp + os.sep)
            source = Path(tmp, f"{name}.c").read_bytes()
            if target is None:
                key = hashlib.sha256(source + ca.__version__.encode() + " ".join(FLAGS).encode()).hexdigest()[:16]
                target = cache_dir() / f"{name}-{key}.so"
            if not target.exists():
                target.parent.mkdir(parents=True, exist_ok=True)
                partial = target.with_suffix(f".{os.getpid()}.tmp")
                src = str(Path(tmp, f"{name}.c"))
                try:
                    subprocess.run([cc, *FLAGS, "-shared", "-fPIC", "-o", str(partial), src],
                                   check=True, capture_output=True)
                except subprocess.CalledProcessError:
                    subprocess.run([cc, *FALLBACK_FLAGS, "-shared", "-fPIC", "-o", str(partial), src],
                                   check=True, capture_output=True)
                os.replace(partial, target)  # another process may race us: both are whole
                _IN_USE.add(str(target.resolve()))
                try:
                    prune_cache(target.parent)
                except OSError:
                    pass  # a cache that cannot be pruned still serves
        return _load(list(originals), target)
    except (OSError, subprocess.CalledProcessError, RuntimeError) as exc:
        if not _WARNED:
            warnings.warn(f"gaussopt: compiling the model failed ({exc}); using CasADi's virtual machine")
            _WARNED = True
        return originals


_IN_USE: set[str] = set()
"""The libraries this process has loaded (resolved paths). Not a cache: the Functions of a
library stay loaded for the life of the process, whatever is cleared, so it is never
pruned while the process runs."""


def _load(names: list[str], target: Path) -> dict[str, ca.Function]:
    """The Functions ``names`` of the library ``target``, which is marked as in use by this
    process and as just used (its modification time: the folder is pruned oldest first)."""
    _IN_USE.add(str(target.resolve()))
    out = {n: ca.external(n, str(target)) for n in names}
    try:
        os.utime(target)
    except OSError:
        pass  # a read-only cache: its order stays
    return out


DEFAULT_BUDGET_MB = 200.0
"""The size [MB] to which :func:`prune_cache` keeps the compile cache by default (a library
is 0.02 to 0.3 MB). ``$GAUSSOPT_CACHE_MAX_MB`` sets another (``inf``: never prune)."""
LIBRARY_NAME = re.compile(r"^[A-Za-z0-9_]+-k?[0-9a-f]{16}\.so$")
"""The file names of the libraries that gaussopt writes: ``<name>-<key>.so``, the key 16
hexadecimal digits (``k`` before it for a library keyed by what determines its source)."""
PARTIAL_NAME = re.compile(r"^[A-Za-z0-9_]+-k?[0-9a-f]{16}\.[0-9]+\.tmp$")
"""The file names of libraries being written (``<name>-<key>.<pid>.tmp``)."""
PARTIAL_AGE = 3600.0
"""Age [s] after which a library left half-written (by a process that died) is removed."""


def cache_budget() -> float:
    """The size budget of the compile cache [MB]: ``$GAUSSOPT_CACHE_MAX_MB``, else
    :data:`DEFAULT_BUDGET_MB`.

    Raises
    ------
    ValueError
        If the variable is set to something other than a number >= 0 (or ``inf``).
    """
    raw = os.environ.get("GAUSSOPT_CACHE_MAX_MB", "").strip()
    if not raw:
        return DEFAULT_BUDGET_MB
    try:
        budget = float(raw)
    except ValueError:
        budget = -1.0
    if not budget >= 0:
        raise ValueError(f"GAUSSOPT_CACHE_MAX_MB: expected a size in MB >= 0 or inf, got {raw!r}")
    return budget


@contextmanager
def _prune_lock(folder: Path) -> Iterator[bool]:
    """Hold the folder's prune lock if no other process holds it: yields whether it is held
    (without ``fcntl``, True unlocked: every removal tolerates a file gone already)."""
    try:
        import fcntl
    except ImportError:
        yield True
        return
    with open(folder / ".prune.lock", "a") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            yield False  # another process is pruning
            return
        try:
            yield True
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def prune_cache(folder: Path | None = None, budget_mb: float | None = None,
                keep: Iterable[Path] = ()) -> list[Path]:
    """Remove the least recently used libraries of the compile cache beyond a size budget.

    The libraries (files named as gaussopt names them, :data:`LIBRARY_NAME`; no other file
    is touched) are kept newest first (by modification time, which a load renews) while
    their total size stays within the budget; the older ones are removed, except those this
    process has loaded and those in ``keep`` (they count towards the budget). Libraries
    left half-written for more than :data:`PARTIAL_AGE` are removed too. When another
    process is pruning the folder, this call does nothing.

    Parameters
    ----------
    folder : Path, optional
        The cache folder (default :func:`cache_dir`).
    budget_mb : float, optional
        The budget [MB] (default :func:`cache_budget`); ``inf`` removes nothing.
    keep : iterable of Path
        Libraries never to remove.

    Returns
    -------
    list of Path
        The files removed.
    """
    folder = Path(cache_dir() if folder is None else folder)
    budget = cache_budget() if budget_mb is None else float(budget_mb)
    if math.isinf(budget) or not folder.is_dir():
        return []
    protected = _IN_USE | {str(Path(k).resolve()) for k in keep}
    removed: list[Path] = []
    with _prune_lock(folder) as locked:
        if not locked:
            return []
        libraries = []
        now = time.time()
        for entry in os.scandir(folder):
            try:
                if not entry.is_file(follow_symlinks=False):
                    continue
                info = entry.stat(follow_symlinks=False)
            except FileNotFoundError:
                continue
            if LIBRARY_NAME.match(entry.name):
                libraries.append((info.st_mtime, entry.name, info.st_size))
            elif PARTIAL_NAME.match(entry.name) and now - info.st_mtime > PARTIAL_AGE:
                removed += _remove(folder / entry.name)
        total, over = 0, False
        for _, name, size in sorted(libraries, reverse=True):  # newest first
            path = folder / name
            if str(path.resolve()) in protected:
                total += size
            elif not over and total + size <= budget * 1e6:
                total += size
            else:
                over = True
                removed += _remove(path)
    return removed


def _remove(path: Path) -> list[Path]:
    """``[path]`` once removed, ``[]`` if it was gone already or cannot be removed."""
    try:
        path.unlink()
    except OSError:
        return []
    return [path]
