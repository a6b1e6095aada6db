"""``gaussopt schema``: the JSON Schema of problem files, for editors with a YAML language
server (completion and checking as you type)."""

from __future__ import annotations

import errno
import json
import os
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
    from ..output.atomic import OutputError, atomic_write
    from ..output.transaction import move_aside
    from ..problem.sections import json_schema

    text = json.dumps(json_schema(), indent=2, ensure_ascii=False) + "\n"
    if args.out is None:
        sys.stdout.write(text)
        return EXIT_OK
    out = Path(args.out)
    if out.is_dir():
        raise BadInput(f"--out {out}: expected a file name, got a folder")
    blocking = next((p for p in out.parents if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        raise BadInput(f"--out {out}: cannot write it ({os.strerror(errno.ENOTDIR)}: {blocking} is a file)")
    try:
        if out.is_file() and out.read_bytes() != text.encode("utf-8"):
            aside = move_aside(out)  # an existing different file is kept, not overwritten
            print(f"gaussopt: note: the earlier {out} was moved to {aside}", file=sys.stderr)
        atomic_write(out, lambda fh: fh.write(text))
    except OSError as exc:  # an OutputError's message names the file and the system's reason
        reason = str(exc) if isinstance(exc, OutputError) else f"{out}: cannot write it ({exc.strerror or exc})"
        raise BadInput(f"--out {reason}") from None
    return EXIT_OK
