"""The whole problem file: its sections, the rules across them, :func:`parse_problem` and
:func:`json_schema`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..frozen import frozen
from ..schema import ABSENT, Custom, Node, ProblemError, expected, mapping, missing
from ..specs import InitialState, Problem
from .control import CONTROL, check_control
from .disturbances import DISTURBANCES, check_disturbances
from .identify import IDENTIFY, check_identify
from .optimize import OPTIMIZE, check_optimization
from .output import OUTPUT
from .robot import ROBOT
from .simulation import INITIAL, NAME, SEED, SIMULATION, VOLTAGES
from .spectra import SPECTRA, check_spectra
from .target import TARGET


@frozen
class _Section:
    """A top-level section: its node (or a parser ``(node, src, path) -> value``)."""

    parse: Node | Callable[[Any, str, str], Any]
    required: bool = False

    @property
    def node(self) -> Node:
        if isinstance(self.parse, Node):
            return self.parse
        return Custom(parse_fn=self.parse, schema={}, default=ABSENT)


_SECTIONS: dict[str, _Section] = {
    "name": _Section(NAME),
    "robot": _Section(ROBOT, required=True),
    "initial": _Section(INITIAL),
    "voltages": _Section(VOLTAGES),
    "simulation": _Section(SIMULATION),
    "target": _Section(TARGET),
    "optimize": _Section(OPTIMIZE),
    "disturbances": _Section(DISTURBANCES),
    "seed": _Section(SEED),
    "output": _Section(OUTPUT),
    "identify": _Section(IDENTIFY),
    "control": _Section(CONTROL),
    "spectra": _Section(SPECTRA),
}
"""The top-level sections and their nodes. To add a section: declare its node (or write a
parser ``(node, src, path) -> value``) and add an entry here; its value is then available to
:func:`parse_problem` as ``parsed[key]`` (the node itself stays in ``Problem.raw``)."""

_REQUIRED_TOGETHER: tuple[tuple[str, str], ...] = (
    ("voltages", "simulation"),
    ("simulation", "voltages"),
    ("optimize", "target"),
    ("control", "target"),
)
"""(a, b): if section a is present, section b must be too."""

_TOGETHER_UNLESS: dict[tuple[str, str], str] = {("simulation", "voltages"): "control"}
"""Rules of :data:`_REQUIRED_TOGETHER` waived when the named section is present (a track
problem has a simulation section for its dt, and no voltages)."""

_CROSS_CHECKS: tuple[Callable[[dict[str, Any], str], None], ...] = (
    check_optimization, check_disturbances, check_identify, check_control, check_spectra)
"""Checks across parsed sections, ``(parsed, src) -> None``, raising ProblemError."""

JSON_SCHEMA_ID = "https://gaussopt.invalid/problem.schema.json"


def json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a problem file, from the same nodes that validate
    it: types, ranges, required and unknown keys, choices, defaults and a description of
    every key. The checks across keys (a < b, increasing times, ...) are the loader's."""
    props = {key: sec.node.json_schema() for key, sec in _SECTIONS.items()}
    deps: dict[str, list[str]] = {}
    waived: dict[str, dict[str, Any]] = {}
    for a, b in _REQUIRED_TOGETHER:
        unless = _TOGETHER_UNLESS.get((a, b))
        if unless is None:
            deps.setdefault(a, []).append(b)
        else:
            waived[a] = {"anyOf": [{"required": [b]}, {"required": [unless]}]}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": JSON_SCHEMA_ID,
        "title": "gaussopt problem file",
        "description": "A wheeled mobile robot, its initial state, and what to do with it: a "
                       "voltage schedule to simulate, a target to optimise for, disturbances.",
        "type": "object",
        "properties": props,
        "required": [k for k, s in _SECTIONS.items() if s.required],
        "additionalProperties": False,
        "dependentRequired": deps,
        "dependentSchemas": waived,
    }


def parse_problem(data: Any, source: str) -> Problem:
    """Validate an already-parsed YAML object and build the :class:`Problem`.

    Parameters
    ----------
    data : Any
        The result of parsing the file (must be a mapping of sections).
    source : str
        Name of the file, used in messages and as ``Problem.source``; its stem is the
        default ``name``.

    Raises
    ------
    ProblemError
        On any malformed, missing, unknown, non-finite or non-physical entry.
    """
    src = str(source)
    if data is None:
        raise ProblemError(f"{src}: expected a mapping of sections (robot, ...), got an empty file")
    if not isinstance(data, dict):
        raise expected(src, "", "a mapping of sections (robot, ...) at top level", data)
    required = tuple(k for k, s in _SECTIONS.items() if s.required)
    optional = tuple(k for k, s in _SECTIONS.items() if not s.required)
    mapping(data, src, "", required, optional)
    for a, b in _REQUIRED_TOGETHER:
        if a in data and b not in data and _TOGETHER_UNLESS.get((a, b)) not in data:
            raise missing(src, b, f" (required when '{a}' is given)")
    parsed = {key: _SECTIONS[key].node.parse(data[key], src, key) for key in _SECTIONS if key in data}
    for check in _CROSS_CHECKS:
        check(parsed, src)
    return Problem(
        name=parsed.get("name") or Path(src).stem,
        robot=parsed["robot"],
        initial=parsed.get("initial") or InitialState(),
        voltages=parsed.get("voltages"),
        simulation=parsed.get("simulation"),
        source=src,
        raw=data,
        target=parsed.get("target"),
        optimize=parsed.get("optimize"),
        disturbances=parsed.get("disturbances"),
        seed=parsed.get("seed"),
        output=parsed.get("output"),
        identify=parsed.get("identify"),
        control=parsed.get("control"),
        spectra=parsed.get("spectra"),
    )
