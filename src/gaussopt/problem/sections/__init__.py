"""The sections of a problem file, declared as schema nodes (:mod:`gaussopt.problem.schema`)
that validate each key and build the specs, and the checks across sections.

One module per section: :mod:`.robot`, :mod:`.simulation` (with ``initial``, ``voltages``,
``name``, ``seed``), :mod:`.disturbances`, :mod:`.target`, :mod:`.optimize`, :mod:`.output`,
:mod:`.identify`, :mod:`.control`, :mod:`.spectra`; each declares its node and its checks
against the other sections. :mod:`.problem_file` is the whole file: :func:`parse_problem` validates with its
sections and runs the checks across them, and :func:`json_schema` exports it for editors
(``gaussopt schema``). Every error is a one-line :class:`gaussopt.problem.schema.ProblemError`
naming the file and the key path. To add a section, write its module and enter its node in
:mod:`.problem_file`.
"""

from __future__ import annotations

from .robot import DATASHEET, MOTORS, PLATFORM, ROAD_RESISTANCE, ROBOT, WHEELS
from .simulation import INITIAL, NAME, SEED, SIMULATION, VOLTAGES, VOLTAGE_KNOT
from .disturbances import (
    DISTURBANCES, MOVING_PAYLOAD, PAYLOAD, ROAD, ROAD_MAX_BUMPS, ROAD_MAX_HARMONICS, ROAD_MIN_STEP, SUSPENSION,
    check_disturbances,
)
from .target import TARGET, parse_target
from .optimize import FINAL, OPTIMIZE, WEIGHTS, check_optimization, check_problem, parse_optimize
from .output import OUTPUT
from .identify import IDENTIFY, check_identify, robot_value
from .control import CONTROL, check_control
from .spectra import SPECTRA, check_spectra
from .problem_file import JSON_SCHEMA_ID, json_schema, parse_problem

__all__ = [
    "CONTROL", "DATASHEET", "DISTURBANCES", "FINAL", "IDENTIFY", "INITIAL", "JSON_SCHEMA_ID", "MOTORS",
    "MOVING_PAYLOAD", "NAME", "OPTIMIZE", "OUTPUT", "PAYLOAD", "PLATFORM", "ROAD", "ROAD_MAX_BUMPS",
    "ROAD_MAX_HARMONICS", "ROAD_MIN_STEP", "ROAD_RESISTANCE", "ROBOT", "SEED", "SIMULATION", "SPECTRA", "SUSPENSION",
    "TARGET", "VOLTAGES", "VOLTAGE_KNOT", "WEIGHTS", "WHEELS", "check_control", "check_disturbances",
    "check_spectra",
    "check_identify", "check_optimization", "check_problem", "json_schema", "parse_optimize", "parse_problem",
    "parse_target", "robot_value",
]
