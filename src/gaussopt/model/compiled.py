"""Compile CasADi Functions to C once and load them from an on-disk cache.

The parameters of the robot are inputs of the model's Functions, so one compiled library
serves every robot: compilation is paid once per model structure (and CasADi version), not
once per run. The cache key is a hash of the generated C source, or, for Functions that
are costly to build (:func:`compiled_by_key`), of what determines that source.

The cache folder is ``$GAUSSOPT_CACHE_DIR``, else ``$XDG_CACHE_HOME/gaussopt``, else
``~/.cache/gaussopt``. Set ``GAUSSOPT_JIT=0`` to use CasADi's virtual machine instead (no C
compiler needed). Without a working C compiler the virtual machine is used as well, with
one warning.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path
from typing import Callable

import casadi as ca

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
    env = os.environ.get("GAUSSOPT_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "gaussopt"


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
        digest = hashlib.sha256(b"by-key 1\0" + key + ca.__version__.encode() + " ".join(FLAGS).encode())
        target = cache_dir() / f"{name}-k{digest.hexdigest()[:16]}.so"
        if target.exists():
            try:
                return {n: ca.external(n, str(target)) for n in names}
            except RuntimeError:
                pass  # unreadable: rebuilt below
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
_SOURCE_KEY: list = []


def source_key() -> bytes | None:
    """A digest of :data:`SOURCES` (the text of every module, in name order), or None when
    they cannot be read (the package is not installed as source files). With CasADi's
    version and the compiler flags it determines the C code of every Function built from
    a model of one kind, without building it (:func:`compiled_by_source`)."""
    if not _SOURCE_KEY:
        root = Path(__file__).resolve().parents[1]
        digest = hashlib.sha256(b"gaussopt sources 1\0")
        try:
            for rel in SOURCES:
                path = root / rel
                files = sorted(path.glob("*.py")) if path.is_dir() else [path]
                for f in files:
                    digest.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
            _SOURCE_KEY.append(digest.digest())
        except OSError:
            _SOURCE_KEY.append(None)
    return _SOURCE_KEY[0]


def compiled_by_source(name: str, text: str, names: list[str],
                       build: Callable[[], list[ca.Function]]) -> dict[str, ca.Function]:
    """:func:`compiled_by_key` keyed by the source that builds the Functions
    (:func:`source_key`) and ``text``: what the build does with it (the model's kind, the
    options, a version to change when ``build`` changes). A library in the cache is loaded
    without calling ``build``, so a process that finds its Functions there never builds
    the model's graph. Without readable source the key is the serialised Functions (they
    are then built every time)."""
    src = source_key()
    if src is None:
        fns = build()
        return compiled_by_key(name, b"".join(f.serialize().encode() for f in fns) + text.encode(),
                               names, lambda: fns)
    return compiled_by_key(name, b"by-source 1\0" + src + text.encode(), names, build)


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
        return {fname: ca.external(fname, str(target)) for fname in originals}
    except (OSError, subprocess.CalledProcessError, RuntimeError) as exc:
        if not _WARNED:
            warnings.warn(f"gaussopt: compiling the model failed ({exc}); using CasADi's virtual machine")
            _WARNED = True
        return originals
