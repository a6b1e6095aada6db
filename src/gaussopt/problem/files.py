"""Problem files on disk: reading YAML safely, :func:`load_problem`, the shipped problems
and the name resolution of the command line.

The loader validates at the edge (:mod:`gaussopt.problem.sections`): every error is a
:class:`ProblemError` whose message names the file, the key path and what was expected.
Nothing downstream re-checks user input.
"""

from __future__ import annotations

import gc
import re
from pathlib import Path
from typing import Any

import yaml

from .limits import BoundedSafeLoader, InputTooLarge
from .schema import MAX_FILE_BYTES, ProblemError, one_line, short_repr
from .sections import parse_problem
from .specs import Problem


# ---- YAML reading --------------------------------------------------------------------


class _StrictSafeLoader(BoundedSafeLoader):
    """A safe YAML loader that also rejects duplicate keys in a mapping (plain safe_load
    silently keeps the last one, which would hide a mistyped file) and reads within the
    bounds of :mod:`gaussopt.problem.limits` (aliases, nesting, integer length)."""


def _construct_mapping_no_duplicates(loader: BoundedSafeLoader, node: yaml.MappingNode) -> Any:
    seen: set[tuple[str, str]] = set()
    for key_node, _ in node.value:
        if isinstance(key_node, yaml.ScalarNode) and key_node.tag != "tag:yaml.org,2002:merge":
            ident = (key_node.tag, key_node.value)
            if ident in seen:
                raise yaml.constructor.ConstructorError(
                    "while constructing a mapping", node.start_mark,
                    f"found duplicate key {short_repr(key_node.value)}", key_node.start_mark,
                )
            seen.add(ident)
    return loader.construct_yaml_map(node)


_StrictSafeLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping_no_duplicates
)


# YAML 1.1 reads "1e-3" (no dot) as a string; accept it as a number, as YAML 1.2 does.
_StrictSafeLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


_MAX_PROBLEM = 200
"""The longest description of a YAML error in a message [characters]."""


def _yaml_error(src: str, err: yaml.YAMLError) -> ProblemError:
    """One line: the first line of the YAML problem plus line and column."""
    mark = getattr(err, "problem_mark", None)
    problem = getattr(err, "problem", None)
    if not problem:
        lines = str(err).splitlines()
        problem = lines[0] if lines else "a syntax error"
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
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
    return parse_problem(parse_yaml(text, src), src)


def parse_yaml(text: str, src: str = "<text>") -> Any:
    """The YAML document in ``text`` as the loader reads it: safe (no tags run), duplicate
    keys refused, ``1e-3`` a number as in YAML 1.2.

    Raises
    ------
    ProblemError
        One line with the line and column of a syntax error.
    """
    collecting = gc.isenabled()
    gc.disable()  # the nodes are many and acyclic: the collector would only slow the load
    try:
        return yaml.load(text, Loader=_StrictSafeLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as err:
        raise _yaml_error(src, err) from None
    except RecursionError:
        raise ProblemError(
            f"{src}: expected valid YAML, got a structure nested too deeply"
        ) from None
    finally:
        if collecting:
            gc.enable()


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


