"""``gaussopt validate``: check problem files without running them, and say what was
understood."""

from __future__ import annotations

import sys

from .common import EXIT_BAD_INPUT, EXIT_OK


def add_parser(sub) -> None:
    val = sub.add_parser("validate", help="check problem files without running them")
    val.add_argument("problems", nargs="+", help="problem files or shipped problem names")
    val.set_defaults(handler=run)


def run(args) -> int:
    from ..problem import (
        DESCRIBE_UNITS,
        ProblemError,
        describe,
        load_problem,
        resolve_problem,
    )

    code = EXIT_OK
    for name in args.problems:
        try:
            problem = load_problem(resolve_problem(name))
        except ProblemError as exc:
            print(f"gaussopt: {exc}", file=sys.stderr)
            code = EXIT_BAD_INPUT
            continue
        print(f"{problem.source}: ok")
        for key, value in describe(problem).items():
            if key in ("source",):
                continue
            unit = DESCRIBE_UNITS.get(key, "")
            text = f"{value:.6g}" if isinstance(value, float) else str(value)
            print(f"  {key:26s} {text} {unit}".rstrip())
        if problem.simulation is not None and problem.voltages is not None:
            from ..simulation.result import estimate_output

            print(f"  {'output':26s} {estimate_output(problem).describe()}")
    return code
