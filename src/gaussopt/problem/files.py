"""Problem files on disk: reading YAML safely, :func:`load_problem`, the shipped problems
and the name resolution of the command line.

The loader validates at the edge (:mod:`gaussopt.problem.sections`): every error is a
:class:`ProblemError` whose message names the file, the key path and what was expected.
Nothing downstream re-checks user input.
"""

from __future__ import annotations

import contextlib
import gc
import hashlib
import marshal
import os
import signal
import sys
import tempfile
import threading
from pathlib import Path
from typing import Any

from .schema import MAX_FILE_BYTES, ProblemError, one_line
from .sections import parse_problem
from .specs import Problem


# ---- YAML reading ----------------------------------------------------------------------


def _yaml_loader() -> tuple[Any, type]:
    """PyYAML and the loader of :func:`parse_yaml` (:class:`gaussopt.problem.limits.StrictSafeLoader`),
    imported when a file is first parsed: a problem read before comes from the tree cache
    (:func:`load_problem`) without them. In the main thread SIGINT and SIGTERM are held
    back while they load (pending, not lost: acted on once they have loaded), as the
    console entry holds them while the library loads."""
    if "gaussopt.problem.limits" not in sys.modules and hasattr(signal, "pthread_sigmask") \
            and threading.current_thread() is threading.main_thread():
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            from . import limits  # noqa: F401
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
    import yaml

    from .limits import StrictSafeLoader

    return yaml, StrictSafeLoader


_MAX_PROBLEM = 200
"""The longest description of a YAML error in a message [characters]."""


def _yaml_error(src: str, err: Any) -> ProblemError:
    """One line: the first line of the YAML problem plus line and column."""
    mark = getattr(err, "problem_mark", None)
    problem = getattr(err, "problem", None)
    if not problem:
        lines = str(err).splitlines()
        problem = lines[0] if lines else "a syntax error"
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    from .limits import InputTooLarge

    kind = "" if isinstance(err, InputTooLarge) else "invalid YAML: "
    problem = problem if len(problem) <= _MAX_PROBLEM else problem[: _MAX_PROBLEM - 3] + "..."
    return ProblemError(one_line(f"{src}: {where}{kind}{problem}"))


def load_problem(path: str | Path) -> Problem:
    """Read, parse (safe YAML) and validate a problem file: a path, or the name of a shipped
    problem (``load_problem("seed_turn")`` works from any folder; see
    :func:`resolve_problem`).

    Raises
    ------
    ProblemError
        If the file is missing, a directory, unreadable, not UTF-8, not YAML, not a mapping,
        or fails any check of :func:`parse_problem`. The message is one line.
    """
    p = resolve_problem(path)
    src = str(p) if p != Path(path) else str(path)
    if p.is_dir():
        raise ProblemError(f"{src}: expected a problem file, got a directory")
    if not p.exists():
        raise ProblemError(f"{src}: expected an existing problem file, got no such file")
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ProblemError(
                f"{src}: expected a problem file of at most {MAX_FILE_BYTES} bytes, "
                f"got {size} bytes"
            )
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
        raise ProblemError(
            f"{src}: expected a UTF-8 text file, got an undecodable byte at offset {err.start}"
        ) from None
    except OSError as err:
        reason = err.strerror or str(err)
        raise ProblemError(one_line(f"{src}: expected a readable file, got {reason}")) from None
    return parse_problem(_cached_tree(text, src), src)


def parse_yaml(text: str, src: str = "<text>") -> Any:
    """The YAML document in ``text`` as the loader reads it: safe (no tags run), duplicate
    keys refused, ``1e-3`` a number as in YAML 1.2.

    Raises
    ------
    ProblemError
        One line with the line and column of a syntax error.
    """
    yaml, loader = _yaml_loader()
    collecting = gc.isenabled()
    gc.disable()  # the nodes are many and acyclic: the collector would only slow the load
    try:
        return yaml.load(text, Loader=loader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as err:
        raise _yaml_error(src, err) from None
    except RecursionError:
        raise ProblemError(
            f"{src}: expected valid YAML, got a structure nested too deeply"
        ) from None
    finally:
        if collecting:
            gc.enable()


# ---- the trees of files read before ------------------------------------------------------

TREE_CACHE_ENTRIES = 256
"""The parsed trees the cache keeps (the most recently read; a tree is a few kB)."""


def cache_root() -> Path:
    """gaussopt's cache folder: ``$GAUSSOPT_CACHE_DIR``, else ``$XDG_CACHE_HOME/gaussopt``,
    else ``~/.cache/gaussopt``. It holds the compiled libraries
    (:func:`gaussopt.model.compiled.cache_dir`) and the parsed problem files
    (:func:`tree_cache_dir`)."""
    env = os.environ.get("GAUSSOPT_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "gaussopt"


def tree_cache_dir() -> Path:
    """The folder of the parsed problem files: ``problems`` in :func:`cache_root`."""
    return cache_root() / "problems"


def _reader_key() -> bytes:
    """What decides the tree of a text besides the text: the source of this module and of
    :mod:`.limits` (the loader), PyYAML's (the size and time of its ``__init__.py``, found
    on ``sys.path`` as the import finds it) and the interpreter's version (marshal's format)."""
    digest = hashlib.sha256(b"gaussopt problem tree\0" + sys.version.encode())
    here = Path(__file__).parent
    for name in ("files.py", "limits.py"):
        digest.update((here / name).read_bytes())
    for entry in sys.path:
        init = os.path.join(entry or ".", "yaml", "__init__.py")
        try:
            info = os.stat(init)
        except OSError:
            continue
        digest.update(f"{init}\0{info.st_size}\0{info.st_mtime_ns}".encode())
        break
    return digest.digest()


def _cached_tree(text: str, src: str) -> Any:
    """The tree of :func:`parse_yaml` for ``text``, from the tree cache when this text was
    read before (keyed by its bytes and :func:`_reader_key`: the same tree, without
    importing PyYAML), else parsed and then kept there (written whole: a temporary file
    renamed; the least recently read beyond :data:`TREE_CACHE_ENTRIES` removed). A tree
    that marshal cannot hold (a YAML timestamp), a folder that cannot be written and an
    entry that cannot be read are parsed as if there were no cache. Errors are never kept:
    a file that fails to parse fails each time with the same message."""
    folder, entry = tree_cache_dir(), None
    try:
        key = hashlib.sha256(_reader_key() + text.encode("utf-8")).hexdigest()[:32]
        entry = folder / f"{key}.tree"
        with open(entry, "rb") as fh:
            tree = marshal.loads(fh.read())
        os.utime(entry)
        return tree
    except (OSError, EOFError, ValueError, TypeError):
        pass
    tree = parse_yaml(text, src)
    if entry is None:  # the reader's source cannot be read: no key
        return tree
    try:
        data = marshal.dumps(tree)
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".", suffix=".tmp", dir=folder)
    except (OSError, ValueError):
        return tree
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, entry)
        _prune_trees(folder)
    except OSError:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
    return tree


def _prune_trees(folder: Path) -> None:
    """Remove the least recently read trees beyond :data:`TREE_CACHE_ENTRIES`."""
    entries = []
    for item in os.scandir(folder):
        if item.name.endswith(".tree"):
            try:
                entries.append((item.stat().st_mtime_ns, item.path))
            except OSError:
                continue
    for _, path in sorted(entries, reverse=True)[TREE_CACHE_ENTRIES:]:
        try:
            os.unlink(path)
        except OSError:
            pass


# ---- shipped problems ----------------------------------------------------------------


def _problems_dir() -> Path:
    """The package-data directory ``gaussopt/problems``: beside the package's modules (as
    ``importlib.resources`` finds it for a package on disk, without importing that: 10 ms
    of start-up), else where ``importlib.resources`` says (a package in an archive)."""
    here = Path(__file__).parent.parent / "problems"
    if here.is_dir():
        return here
    from importlib import resources  # pragma: no cover - a package not on disk

    try:  # pragma: no cover
        d = Path(str(resources.files("gaussopt") / "problems"))
        if d.is_dir():
            return d
    except (ModuleNotFoundError, TypeError, ValueError):  # pragma: no cover
        pass
    return Path(__file__).resolve().parent.parent / "problems"  # pragma: no cover


def shipped_problems() -> list[Path]:
    """The problem files shipped with the package, sorted by name."""
    return sorted(_problems_dir().glob("*.yaml"))


def default_problem_path() -> Path:
    """The shipped ``seed_turn.yaml`` (the seed paper's scenario)."""
    return _problems_dir() / "seed_turn.yaml"


def resolve_problem(arg: str | Path | None) -> Path:
    """Map a command-line argument to a problem file.

    ``None`` gives :func:`default_problem_path`; an existing file is returned as is; a bare
    name (``seed_turn`` or ``seed_turn.yaml``, no folder in it) names a shipped problem, even
    when a folder of that name stands in the working directory (a run's output folder often
    does); anything else that exists is returned for :func:`load_problem` to refuse.

    Raises
    ------
    ProblemError
        If ``arg`` is neither an existing path nor the name of a shipped problem.
    """
    if arg is None:
        return default_problem_path()
    p = Path(arg)
    if p.is_file():
        return p
    text = str(arg)
    shipped = {q.stem: q for q in shipped_problems()}
    if "/" not in text and "\\" not in text:
        stem = text[: -len(".yaml")] if text.endswith(".yaml") else text
        if stem in shipped:
            return shipped[stem]
    if p.exists():
        return p
    raise ProblemError(
        one_line(
            f"{text}: expected an existing problem file or a shipped problem name "
            f"(one of: {', '.join(sorted(shipped))}), got no such file"
        )
    )


