"""The ``gaussopt`` command: :func:`main` parses the command line and hands it to the
command's module (one per command: :mod:`.simulate`, :mod:`.optimize`, :mod:`.track`,
:mod:`.identify`, :mod:`.validate` and ``problems``, :mod:`.folders` for ``report`` and
``animate``, :mod:`.schema`, :mod:`.completion`; :mod:`.common` holds what they share). A
command parses, loads, calls the library and writes; no physics here.

Exit codes: 0 ok, 2 bad input, 3 solver or simulation failure, 130 interrupted.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys

import gaussopt

from . import completion, folders, identify, optimize, schema, simulate, spectra, track, validate
from .common import (
    EXIT_BAD_INPUT,
    EXIT_FAILURE,
    EXIT_INTERRUPTED,
    EXIT_OK,
    BadInput,
    InterruptOnSigterm,
    close_open_lines,
    problem_message,
)

DESCRIPTION = """\
gaussopt simulates a differential-drive wheeled robot (a platform, two driven wheels, two
DC motors, front casters) by Gauss's principle of least constraint: one quadratic program
per time step over the bodies' accelerations, with exact rolling constraints, rolling
friction with stick, rough roads, payloads and wheel slip. It reports the constraint
reactions (eq. 18-19), and it optimises the motor voltages that follow a target path by
direct collocation on the same model."""

EXAMPLES = (
    ("gaussopt problems", "the shipped problems"),
    ("gaussopt simulate seed_turn --report", "the seed's scenario, into runs/seed_turn"),
    ("gaussopt simulate rough_road --runs 100 --seed 3", "an ensemble of 100 seeded roads"),
    ("gaussopt optimize figure_eight --out fig8", "voltages that drive a figure eight"),
    ("gaussopt report fig8", "report.html of a folder gaussopt wrote"),
    ("gaussopt animate runs/seed_turn", "animation.gif of a run"),
    ("gaussopt validate my_robot.yaml", "check a problem file"),
    ('eval "$(gaussopt completion bash)"', "tab completion (bash, zsh)"),
)
"""The examples of the top-level help: (command line, what it does)."""

EPILOG_TAIL = """\
A PROBLEM is a problem file (YAML) or the name of a shipped problem. `gaussopt COMMAND -h`
shows a command's options. Exit codes: 0 ok, 2 bad input, 3 solver or simulation failure,
130 interrupted (Ctrl-C or SIGTERM; what was finished is written and marked incomplete)."""


class _Parser(argparse.ArgumentParser):
    """argparse whose usage errors are one line on stderr and exit with the bad-input code."""

    def error(self, message):  # pragma: no cover - exercised through main()
        """Print ``message`` and where the usage is as one line on stderr, and exit with the
        bad-input code."""
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} -h)\n")


def _quiet_stdout() -> None:
    """Point standard output at the null device: its reader is gone (a closed pipe, as in
    ``gaussopt problems | head -1``), and the interpreter's last flush must not fail."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # no file descriptor (a captured stream)
        pass


def _epilog() -> str:
    """The top-level help's epilog: :data:`EXAMPLES` in two columns, then :data:`EPILOG_TAIL`."""
    width = max(len(cmd) for cmd, _ in EXAMPLES)
    lines = ["examples:"] + [f"  {cmd.ljust(width)}  {what}" for cmd, what in EXAMPLES]
    return "\n".join(lines) + "\n\n" + EPILOG_TAIL


def parser() -> argparse.ArgumentParser:
    """The command line: one subcommand per command module."""
    ap = _Parser(prog="gaussopt", description=DESCRIPTION, epilog=_epilog(),
                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=f"gaussopt {gaussopt.__version__}")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser, metavar="COMMAND",
                            title="commands")
    simulate.add_parser(sub)
    optimize.add_parser(sub)
    validate.add_parser(sub)
    validate.add_problems_parser(sub)
    folders.add_parsers(sub)
    track.add_parser(sub)
    identify.add_parser(sub)
    spectra.add_parser(sub)
    schema.add_parser(sub)
    completion.add_parser(sub, ap)
    return ap


def _problem_args(args) -> list[str]:
    """The command's problem arguments (for "did you mean")."""
    names = getattr(args, "problems", None) or []
    one = getattr(args, "problem", None)
    return [str(n) for n in ([one] if one is not None else []) + list(names)]


def preload() -> tuple[type[Exception], ...]:
    """Import the library every command needs (CasADi and NumPy among it), and return the
    error types :func:`main` turns into exit codes: the QP's, the output's, the problem
    file's and the simulation's. The console script calls it with the stop signals held
    back, so that a Ctrl-C cannot land inside a compiled module's initialisation."""
    from ..model.qp import QPError
    from ..output.atomic import OutputError
    from ..problem import ProblemError
    from ..simulation.simulator import SimulationError

    return QPError, OutputError, ProblemError, SimulationError


def main(argv: list[str] | None = None) -> int:
    """Run a command line.

    Parameters
    ----------
    argv : list of str, optional
        The arguments without the program name (default: ``sys.argv[1:]``, as argparse
        reads it).

    Returns
    -------
    int
        The exit code: 0 ok, 2 bad input, 3 solver or simulation failure, 130 interrupted
        (Ctrl-C or SIGTERM). A usage error exits with 2 through argparse, with one line on
        stderr. A closed standard output (its reader stopped reading) ends the command
        quietly with 0.
    """
    try:  # a signal while the library loads or the line is parsed is an interruption like any other
        from ..runtime.signals import forget_result, result_in_place

        forget_result()
        QPError, OutputError, ProblemError, SimulationError = preload()
        args = parser().parse_args(argv)
    except KeyboardInterrupt:
        print("gaussopt: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED

    try:
        with InterruptOnSigterm():  # SIGTERM ends a command as Ctrl-C does (exit 130)
            code = args.handler(args)
            sys.stdout.flush()
            return code
    except BrokenPipeError:  # the reader of standard output stopped reading: end quietly
        _quiet_stdout()
        return EXIT_OK
    except ProblemError as exc:
        print(f"gaussopt: {problem_message(str(exc), _problem_args(args))}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (BadInput, OutputError) as exc:
        print(f"gaussopt: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (SimulationError, QPError) as exc:
        print(f"gaussopt: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        if result_in_place():  # a signal after the complete result was put in place is ignored
            close_open_lines(None)
            return EXIT_OK
        close_open_lines("interrupted")
        print("gaussopt: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def run() -> None:  # pragma: no cover - the console-script entry point
    """The ``gaussopt`` console script: :func:`main` on ``sys.argv``, then exit with its code."""
    code = main(sys.argv[1:])
    # the command is over and its outputs say how it ended: a Ctrl-C or SIGTERM that lands
    # now, while the interpreter shuts down, must not kill it with another exit status
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    forget_caught_interrupt()
    sys.exit(code)


def forget_caught_interrupt() -> None:
    """Clear CPython's note of a KeyboardInterrupt that ended a string ``exec`` or ``eval``
    (a dataclass or named tuple being made when the signal came), which the command caught
    and handled: under ``python -m`` the interpreter would otherwise end itself by SIGINT
    after exiting with the command's code. A string ``exec`` clears that note as it starts."""
    exec("None", {})  # noqa: S102 - a constant string: only to clear the interpreter's note
