"""``gaussopt optimize``: the motor voltages that follow a problem's target."""

from __future__ import annotations

import sys
from pathlib import Path

from .common import output_folder
from .common import (
    EXIT_FAILURE,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_UNTRUSTED,
    BadInput,
    LineInPlace,
    StopOnSignal,
    duration_text,
)
from .folders import write_report_of


def add_parser(sub) -> None:
    """Add the ``optimize`` subcommand to ``sub`` (the top-level parser's subparsers)."""
    opt = sub.add_parser(
        "optimize", help="optimise the voltages that follow a problem's target",
        description="Compute the motor voltages U1(t), U2(t) that make the robot follow the "
                    "problem's target path, by direct collocation (IPOPT), and replay them in the "
                    "exact simulator. Ctrl-C or SIGTERM stops at the next IPOPT iteration and "
                    "writes the last iterate, marked interrupted (exit code 130).")
    opt.add_argument("problem", help="problem file with a target section, or a shipped problem name")
    opt.add_argument("--out", default=None, help="output folder (default: runs/<problem name>)")
    opt.add_argument("--intervals", type=int, default=None, help="override optimize.intervals")
    opt.add_argument("--scheme", choices=("legendre", "radau", "hermite_simpson"), default=None,
                     help="override optimize.scheme")
    opt.add_argument("--degree", type=int, default=None, help="override optimize.degree")
    opt.add_argument("--warm-start", default=None,
                     help="start from a previous output folder (its trajectory.csv and voltages.csv)")
    opt.add_argument("--no-plots", action="store_true", help="write the CSV and JSON files only")
    opt.add_argument("--report", action="store_true",
                     help="then write report.html and report.md into the output folder")
    opt.add_argument("--verbose", action="store_true", help="one line per IPOPT iteration")
    opt.add_argument("--quiet", action="store_true", help="print nothing but errors")
    opt.set_defaults(handler=run)


def run(args) -> int:
    """``gaussopt optimize``: the voltages that follow the problem's target, written with the replay into the output folder; the figures are drawn by a forked process.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit code: 0 ok, 2 bad input, 3 IPOPT failed (the best iterate is written), 4 IPOPT converged but the replay misses the target by more than ``optimize.target_tolerance``, 130 interrupted (the last iterate is written).
    """
    from ..output.figure_process import figures_forked

    # forked first, while this process has one thread: it imports matplotlib meanwhile
    with figures_forked(not args.no_plots) as figures:
        return _optimize(args, figures)


def _optimize(args, figures) -> int:
    """The work of :func:`run`; ``figures`` is the process that draws the figures, or None
    (``--no-plots``)."""
    from ..optimal import OptimizeError, Optimizer
    from ..output.atomic import prepare_output_dir
    from ..output.folders import FolderError, read_warm_start
    from ..output.transaction import ResultFolder
    from ..problem import load_problem, resolve_problem
    from ..problem.specs import nominal_problem, perturbed_sections

    problem = load_problem(resolve_problem(args.problem))
    if problem.target is None:
        raise BadInput(f"{problem.source}: target: missing: `optimize` needs a target section")
    left_out = perturbed_sections(problem)  # a `gaussopt track` problem: plan for the nominal robot
    planned_for = f"the nominal robot (without {', '.join(left_out)})" if left_out else None
    if left_out:
        problem = nominal_problem(problem)
        if not args.quiet:
            print(f"gaussopt: note: {problem.source}: optimize plans for {planned_for}; "
                  "`gaussopt track` runs the plan against them", file=sys.stderr)
    overrides = {k: v for k, v in (("intervals", args.intervals), ("scheme", args.scheme),
                                   ("degree", args.degree)) if v is not None}
    if "intervals" in overrides and overrides["intervals"] < 1:
        raise BadInput(f"--intervals: expected a positive integer, got {args.intervals}")
    if "degree" in overrides and not 1 <= overrides["degree"] <= 9:
        raise BadInput(f"--degree: expected an integer in [1, 9], got {args.degree}")
    if args.warm_start and not Path(args.warm_start).exists():
        raise BadInput(f"--warm-start {args.warm_start}: expected a previous optimize output folder (or its "
                       "voltages.csv), got no such file or folder")
    out = output_folder(args.out, problem.name)
    existed = out.is_dir()
    prepare_output_dir(out)  # a bad --out is found before the work (OutputError: exit 2)
    ResultFolder(out)  # a folder of its own, not the current one (OutputError: exit 2)
    progress = None
    if args.verbose:
        progress = lambda line: print(line, file=sys.stderr, flush=True)  # noqa: E731
    elif not args.quiet:
        progress = LineInPlace(sys.stderr, tty=None)  # in place on a terminal, else every few seconds
    with StopOnSignal() as stop:
        try:
            warm = read_warm_start(args.warm_start) if args.warm_start else None
            opt = Optimizer(problem, overrides=overrides, progress=progress, should_stop=stop)
            w0 = opt.guess_from_run(warm) if warm is not None else None
            result = None if stop() else opt.solve(w0=w0)
            if result is not None:
                result.planned_for = planned_for
        except (OptimizeError, FolderError) as exc:
            _remove_if_empty(out, existed)
            raise BadInput(str(exc)) from None
        finally:
            if isinstance(progress, LineInPlace):
                progress.close("interrupted" if stop() else None)
        if result is None:  # stopped while the NLP was being built: no iterate to keep
            _remove_if_empty(out, existed)
            print("gaussopt: interrupted before the first IPOPT iteration; nothing written", file=sys.stderr)
            return EXIT_INTERRUPTED
        folder = _save(result, out, args, figures, problem.name, stop)
    if folder is None:
        return EXIT_FAILURE
    out = folder.final
    info = result.summary()
    if not args.quiet:
        rp = "n/a" if info["replay_max_deviation_m"] is None else f"{1e3 * info['replay_max_deviation_m']:.3g} mm"
        print(
            f"{problem.name}: {result.status} {'after' if result.interrupted else 'in'} {result.iterations} iterations, "
            f"{result.solve_time_s:.2f} s; objective {result.objective:.6g}; tracking max "
            f"{1e3 * info['max_tracking_error_m']:.3g} mm, rms {1e3 * info['rms_tracking_error_m']:.3g} mm; "
            f"replay {rp} -> {out}"
        )
    if args.report:
        write_report_of(out, args.quiet)
    if result.interrupted:
        where = next((f"in stage {k + 1} of the continuation" for k, s in enumerate(result.stages)
                      if s.get("status") == "interrupted"), "")
        if not where:
            where = "during the replay" if result.replay is not None else "between two solves"
        print(f"gaussopt: interrupted {where} after {result.iterations} IPOPT iterations "
              f"({duration_text(result.solve_time_s)} of solving); the last iterate is in {out} "
              f'(summary.json: "complete": false)', file=sys.stderr)
        return EXIT_INTERRUPTED
    if folder.interrupted_late:  # a signal came while the finished result was being written
        print(f'gaussopt: interrupted while the outputs were written; they are in {out}, marked '
              f'"complete": false', file=sys.stderr)
        return EXIT_INTERRUPTED
    if not result.success:
        mv = result.most_violated
        where = (f"{mv.get('group')} of {mv.get('component')} in interval {mv.get('interval')} "
                 f"(t = {mv.get('t_s', float('nan')):.4g} s), violation {mv.get('violation_si', float('nan')):.3g} "
                 f"{mv.get('unit', '')}"
                 if "interval" in mv else f"{mv.get('group', 'none')}")
        print(f"gaussopt: IPOPT failed: {result.status}; most violated: {where}; hint: {result.hint}; "
              f"the best iterate is in {out}", file=sys.stderr)
        return EXIT_FAILURE
    for warning in info["warnings"]:
        print(f"gaussopt: optimize: warning: {warning}", file=sys.stderr)
    if not info["target_reached"]:
        return EXIT_UNTRUSTED
    return EXIT_OK


def _save(result, out: Path, args, figures, name: str, stop):
    """Write the result into its folder (:class:`gaussopt.output.transaction.ResultFolder`)
    and put it in place; the folder, or None after a write failure (said on stderr, and
    ``summary.json`` says ``"complete": false``)."""
    from ..output.transaction import ResultFolder

    with ResultFolder(out) as folder:
        try:
            result.save(folder.path, plots=not args.no_plots, figures=figures)
        except OSError as exc:  # a full disk, ...: no table is left without a summary.json
            folder.fail("summary.json", {"kind": "optimize", "name": name, "status": "write failed",
                                         "message": str(exc)})
            folder.settle(False)
            print(f"gaussopt: {exc}; the optimisation's outputs are incomplete", file=sys.stderr)
            return None
        folder.settle(bool(result.summary().get("complete")), stop)
    if folder.note is not None:
        print(f"gaussopt: note: {folder.note}", file=sys.stderr)
    return folder


def _remove_if_empty(out: Path, existed: bool) -> None:
    """Remove an output folder this command created and wrote nothing into."""
    if not existed:
        try:
            out.rmdir()
        except OSError:
            pass
