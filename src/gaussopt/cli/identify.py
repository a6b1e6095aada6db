"""``gaussopt identify``: robot parameters and the reactions along the motion, from a
measured log."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .common import example_epilog, missing_folders, output_folder, remove_empty_folders
from .common import EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK, EXIT_UNTRUSTED, BadInput, Progress, StopOnSignal
from .folders import write_report_of


class _FitProgress:
    """IPOPT's iterations of the fit on one progress line: redrawn in place on a terminal,
    a line every few seconds elsewhere (:class:`gaussopt.cli.common.Progress`)."""

    def __init__(self, stream):
        self.line = Progress("identifying", stream, tty=None)

    def __call__(self, line: str) -> None:
        """Show IPOPT's iteration ``line``."""
        words = line.split()
        self.line.text(" ".join(words), where=" ".join(words[:2]) if words[:1] == ["iter"] else None)

    def close(self, outcome: str | None = None) -> None:
        """End the line (saying ``outcome``, e.g. ``interrupted``, if given)."""
        if self.line.tty:  # the solve's child process drew the line: this process's copy has not seen it
            self.line.width = max(self.line.width, 1)
        self.line.close(outcome)


def add_parser(sub) -> None:
    """Add the ``identify`` subcommand to ``sub`` (the top-level parser's subparsers)."""
    idf = sub.add_parser(
        "identify", help="identify robot parameters and the reactions from a measured log",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Fit the free parameters of the problem's identify section (and the initial\n"
                    "state, unless given) to a measured log (t, U1, U2 and measured columns) by\n"
                    "collocation and IPOPT. Writes identified.yaml, the fit's standard deviations\n"
                    "and identifiability, and the reactions along the fitted motion.",
        epilog=example_epilog(
            ("gaussopt identify identify_demo", "fit the shipped demo's log"),
            ("gaussopt identify my_robot.yaml --log run1.csv", "fit your robot to your log")))
    idf.add_argument("problem", help="problem file with an identify section, or a shipped problem name")
    idf.add_argument("--log", default=None,
                     help="the measured log (CSV: t, U1, U2 and measured columns; default: identify.log)")
    idf.add_argument("--out", default=None, help="output folder (default: runs/<problem name>)")
    idf.add_argument("--no-plots", action="store_true", help="write the CSV, JSON and YAML files only")
    idf.add_argument("--report", action="store_true", help="then write report.html and report.md into the folder")
    idf.add_argument("--verbose", action="store_true", help="one line per IPOPT iteration")
    idf.add_argument("--quiet", action="store_true", help="print nothing but errors")
    idf.set_defaults(handler=run)


def _one_line(exc: BaseException, limit: int = 300) -> str:
    """A solver's message (CasADi's run over several lines, with source paths) as one line:
    its last non-empty lines joined, at most ``limit`` characters."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    text = " ".join(lines[-2:]) if lines else type(exc).__name__
    return text if len(text) <= limit else "..." + text[-limit:]


def run(args) -> int:
    """``gaussopt identify``: the fit of the problem's ``identify`` section to the measured log, written into the output folder (``identified.yaml`` and the reactions along the motion).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit code: 0 ok, 2 bad input, 3 the fit failed (the last iterate is written), 4 the fit converged but its starts disagree (see ``warnings``), 130 interrupted (the last iterate is written).
    """
    from ..estimation import IdentifyError, Identifier, LogError
    from ..estimation.identifier import default_log_path
    from ..estimation.log import read_log
    from ..output.atomic import OutputError, prepare_output_dir
    from ..output.transaction import ResultFolder
    from ..problem import load_problem, resolve_problem

    problem = load_problem(resolve_problem(args.problem))
    if problem.identify is None:
        raise BadInput(f"{problem.source}: identify: missing: `identify` needs an identify section")
    try:
        log = Path(args.log) if args.log else default_log_path(problem)
        made = missing_folders(output_folder(args.out, problem.name))
        out = prepare_output_dir(output_folder(args.out, problem.name))
        ResultFolder(out)  # a folder of its own, not the current one
    except (IdentifyError, OutputError) as exc:
        raise BadInput(str(exc)) from None
    progress = None
    if args.verbose:
        progress = lambda line: print(line, file=sys.stderr, flush=True)  # noqa: E731
    elif not args.quiet:
        progress = _FitProgress(sys.stderr)
    with StopOnSignal() as stop:
        try:
            spec = problem.identify
            measured = read_log(log, spec.measured, spec.voltage_hold)
            if isinstance(progress, _FitProgress) and not progress.line.tty:  # on a pipe: say it at once
                print(f"  identifying: {measured.rows} rows of {log} (setting up the fit)", file=sys.stderr, flush=True)
            result = Identifier(problem, measured, progress=progress, should_stop=stop, isolate=True).solve()
        except (LogError, IdentifyError) as exc:
            remove_empty_folders(made)  # refused: the folders made for it go again
            raise BadInput(str(exc)) from None
        except (RuntimeError, FloatingPointError) as exc:  # the solver's own assertion (a NaN, ...)
            remove_empty_folders(made)  # nothing was written: no empty folder is left
            print(f"gaussopt: identify: the fit failed in the solver: {_one_line(exc)}", file=sys.stderr)
            return EXIT_FAILURE
        finally:
            if isinstance(progress, _FitProgress):
                progress.close("interrupted" if stop() else None)
        with ResultFolder(out) as folder:
            try:
                result.save(folder.path, plots=not args.no_plots)
            except OSError as exc:  # a full disk, ...: no table is left without a summary.json
                folder.fail("summary.json", {"kind": "identify", "name": problem.name, "status": "write failed",
                                             "message": str(exc)})
                out = folder.settle(False)
                print(f"gaussopt: {exc}; the fit's outputs are incomplete", file=sys.stderr)
                return EXIT_FAILURE
            out = folder.settle(bool(result.complete), stop)
    if folder.note is not None:
        print(f"gaussopt: note: {folder.note}", file=sys.stderr)
    if not args.quiet:
        est = "; ".join(f"{k.split('.', 1)[1]} = {v['value']:.6g} +- {v['std']:.2g}"
                        for k, v in result.parameters.items())
        rms = ", ".join(f"{c} {v:.3g}" for c, v in result.residual_rms.items())
        print(f"{problem.name}: {result.status} in {result.iterations} iterations, "
              f"{result.timings.get('solve', 0.0):.2f} s; {est}; residual rms {rms} -> {out}")
    for note in result.identifiability:
        print(f"gaussopt: identify: note: {note['message']}", file=sys.stderr)
    for warning in result.warnings:
        print(f"gaussopt: identify: warning: {warning}", file=sys.stderr)
    down = result.fit.get("loss", {}).get("down_weighted_count")
    if down:
        print(f"gaussopt: identify: note: the soft_l1 loss down-weights {down} samples (summary.json lists "
              "them under loss.down_weighted)", file=sys.stderr)
    if args.report and not result.interrupted:
        write_report_of(out, args.quiet)
    if result.interrupted:
        print(f"gaussopt: interrupted after {result.iterations} iterations; the last iterate is in {out} "
              "(summary.json says complete: false)", file=sys.stderr)
        return EXIT_INTERRUPTED
    if folder.interrupted_late:  # a signal came while the outputs were written
        print(f'gaussopt: interrupted while the outputs were written; they are in {out}, marked '
              f'"complete": false', file=sys.stderr)
        return EXIT_INTERRUPTED
    if not result.success:
        print(f"gaussopt: the fit failed: IPOPT: {result.status} after {result.iterations} iterations; "
              f"the last iterate is in {out}", file=sys.stderr)
        return EXIT_FAILURE
    if result.warnings:
        return EXIT_UNTRUSTED
    return EXIT_OK
