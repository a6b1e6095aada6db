"""The ``gaussopt`` command: :func:`main` parses the command line and hands it to the
command's module (one per command: :mod:`.simulate`, :mod:`.optimize`, :mod:`.validate`,
:mod:`.folders`). A command parses, loads, calls the library and writes; no physics here.

Exit codes: 0 ok, 2 bad input, 3 solver or simulation failure, 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys

from . import folders, optimize, simulate, track, validate
from .common import EXIT_BAD_INPUT, EXIT_FAILURE, EXIT_INTERRUPTED, BadInput


class _Parser(argparse.ArgumentParser):
    """argparse whose usage errors exit with the bad-input code."""

    def error(self, message):  # pragma: no cover - exercised through main()
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def parser() -> argparse.ArgumentParser:
    """The command line: one subcommand per command module."""
    ap = _Parser(prog="gaussopt", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)
    simulate.add_parser(sub)
    optimize.add_parser(sub)
    validate.add_parser(sub)
    folders.add_parsers(sub)
    track.add_parser(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (without the program name); return the exit code."""
    from ..model.qp import QPError
    from ..problem import ProblemError
    from ..simulation.simulator import SimulationError

    args = parser().parse_args(argv)
    try:
        return args.handler(args)
    except (ProblemError, BadInput) as exc:
        print(f"gaussopt: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (SimulationError, QPError) as exc:
        print(f"gaussopt: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print("gaussopt: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def run() -> None:  # pragma: no cover - the console-script entry point
    sys.exit(main(sys.argv[1:]))
