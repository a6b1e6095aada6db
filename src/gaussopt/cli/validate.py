"""``gaussopt validate``: check problem files without running them, and say what was
understood; ``gaussopt problems`` (or ``validate --list``): the shipped problems."""

from __future__ import annotations

import sys
from pathlib import Path

from .common import EXIT_BAD_INPUT, EXIT_OK, BadInput, problem_message


def add_parser(sub) -> None:
    """Add the ``validate`` subcommand to ``sub`` (the top-level parser's subparsers)."""
    val = sub.add_parser("validate", help="check problem files without running them",
                         description="Check problem files without running them, and print what "
                                     "was understood: m, J, c, L/R, static loads, friction bounds, "
                                     "breakaway voltages, steps.")
    val.add_argument("problems", nargs="*", metavar="PROBLEM", help="problem files or shipped problem names")
    val.add_argument("--list", action="store_true", help="list the shipped problems instead")
    val.set_defaults(handler=run)


def add_problems_parser(sub) -> None:
    """Add the ``problems`` subcommand to ``sub`` (the top-level parser's subparsers)."""
    lst = sub.add_parser("problems", help="list the shipped problems",
                         description="List the problems shipped with gaussopt: their names (to "
                                     "give to a command or to validate), the command they are for "
                                     "(simulate, optimize, track or identify), and what they show.")
    lst.set_defaults(handler=run_list)


def run(args) -> int:
    """``gaussopt validate``: each problem file loaded and what was understood printed (``--list``: :func:`run_list`).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit code: 0 if every problem is valid, 2 if one is not (the others are still checked).
    """
    from ..problem import (
        DESCRIBE_UNITS,
        ProblemError,
        describe,
        load_problem,
        resolve_problem,
    )

    if args.list:
        if args.problems:
            raise BadInput("--list takes no problem names (it lists the shipped problems)")
        return run_list(args)
    if not args.problems:
        raise BadInput("validate: expected one or more problem files or names (or --list)")
    code = EXIT_OK
    for name in args.problems:
        try:
            problem = load_problem(resolve_problem(name))
        except ProblemError as exc:
            print(f"gaussopt: {problem_message(str(exc), [name])}", file=sys.stderr)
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
        step_warning(problem)
    return code


def step_warning(problem) -> None:
    """Warn on stderr when the problem's step is coarse for its motors (the rule of
    :func:`gaussopt.simulation.result.coarse_step`, whose runs then warn that their energy
    balance misses); a warning only, the problem stays valid."""
    from ..simulation.result import COARSE_STEP, coarse_step

    if problem.simulation is None:
        return
    why = coarse_step(problem)
    if why is not None:
        tau = problem.robot.electrical_time_constant
        print(f"gaussopt: warning: {problem.source}: simulation.dt = {problem.simulation.dt:g} s is coarse "
              f"({why}): a run integrates the currents' transients coarsely and its energy balance "
              f"misses; dt <= {COARSE_STEP * tau:.3g} s integrates them", file=sys.stderr)


ABBREVIATIONS = ("fig", "figs", "eq", "eqs", "e.g", "i.e", "cf", "vs", "approx", "no", "ref")
"""Words whose trailing full stop does not end a sentence (compared in lower case)."""


def first_sentence(text: str) -> str:
    """The first sentence of ``text``: up to the first full stop that is outside
    parentheses, not the end of an abbreviation (:data:`ABBREVIATIONS`) and followed by a
    space and a capital letter or a digit, or by the end of ``text``; ``text`` whole if none is."""
    depth = 0
    for k, ch in enumerate(text):
        depth += (ch == "(") - (ch == ")")
        if ch != "." or depth > 0:
            continue
        rest = text[k + 1:]
        if rest and not (rest[0] == " " and (rest[1:2].isupper() or rest[1:2].isdigit())):
            continue
        word = text[:k].rsplit(" ", 1)[-1].lstrip("(").lower()
        if word in ABBREVIATIONS:
            continue
        return text[: k + 1]
    return text


def problem_kind(problem) -> str:
    """The command a loaded problem is for: ``identify`` (an identify section), ``track`` (a
    control section), ``optimize`` (a target), else ``simulate``."""
    if problem.identify is not None:
        return "identify"
    if problem.control is not None:
        return "track"
    if problem.target is not None:
        return "optimize"
    return "simulate"


def header_summary(path: Path, width: int = 72) -> str:
    """What a shipped problem shows: the first sentence of its file's opening comment, with
    the ``name:`` it starts with left out."""
    lines = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.startswith("#"):
            break
        lines.append(line.lstrip("#").strip())
    text = " ".join(lines)
    if text.startswith(f"{path.stem}:"):
        text = text[len(path.stem) + 1:].strip()
    text = first_sentence(text)
    if len(text) > width:
        text = text[: width - 3].rsplit(" ", 1)[0] + "..."
    return text


def run_list(args) -> int:  # noqa: ARG001
    """``gaussopt problems``: the shipped problems, one a line (name, the command they are
    for by :func:`problem_kind`, what they show). ``args`` is not read. Returns the exit code 0."""
    from ..problem import ProblemError, load_problem, shipped_problems

    rows = []
    for path in shipped_problems():
        try:
            problem = load_problem(path)
        except ProblemError as exc:  # pragma: no cover - every shipped problem is tested
            rows.append((path.stem, "?", str(exc)))
            continue
        rows.append((path.stem, problem_kind(problem), header_summary(path)))
    wn = max(len(r[0]) for r in rows)
    wc = max(len(r[1]) for r in rows)
    print(f"{'name'.ljust(wn)}  {'for'.ljust(wc)}  what it shows")
    for name, uses, what in rows:
        print(f"{name.ljust(wn)}  {uses.ljust(wc)}  {what}")
    return EXIT_OK
