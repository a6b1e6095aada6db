"""``gaussopt schema``: the JSON Schema of problem files, for editors with a YAML language
server (completion and checking as you type)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from .common import EXIT_OK, BadInput


def add_parser(sub) -> None:
    """Add the ``schema`` subcommand to ``sub`` (the top-level parser's subparsers)."""
    sch = sub.add_parser(
        "schema", help="print the JSON Schema of problem files (for editors)",
        description="Print the JSON Schema of problem files, made from the same declarations that "
                    "validate them. Point a YAML language server at it, e.g. with the first line "
                    "'# yaml-language-server: $schema=problem.schema.json' in a problem file.")
    sch.add_argument("--out", default=None, metavar="FILE", help="write it to FILE instead of printing it")
    sch.set_defaults(handler=run)


def run(args) -> int:
    """``gaussopt schema``: the JSON Schema of problem files, on stdout or into ``--out``.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit code: 0 ok (a bad ``--out`` raises).
    """
    from ..output.atomic import atomic_write
    from ..problem.sections import json_schema

    text = json.dumps(json_schema(), indent=2, ensure_ascii=False) + "\n"
    if args.out is None:
        sys.stdout.write(text)
        return EXIT_OK
    out = Path(args.out)
    if out.is_dir():
        raise BadInput(f"--out {out}: expected a file name, got a folder")
    try:
        atomic_write(out, lambda fh: fh.write(text))
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise BadInput(f"--out {out}: cannot write the schema there ({reason})") from None
    return EXIT_OK
