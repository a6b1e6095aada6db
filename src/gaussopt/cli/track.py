"""``gaussopt track``: closed-loop tracking of a problem's target under its random
disturbances (MPC, LQR or the open loop), with the plan's open loop beside it; or an
ensemble of realisations (``--runs N``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .common import example_epilog, output_folder
from .common import (
    EXIT_DIVERGED, EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK, BadInput, LineInPlace, StopOnSignal, flag_message,
    missing_folders, progress_printer, remove_empty_folders,
)

CONTROLLERS = ("mpc", "lqr", "open_loop")
SOLVERS = ("rti", "sqp", "ipopt")


def add_parser(sub) -> None:
    tr = sub.add_parser(
        "track", help="closed-loop tracking of a target under random disturbances",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Plan the voltages that follow the problem's target (as optimize does), then\n"
                    "follow it in closed loop (MPC or LQR on the nominal model) while the simulator\n"
                    "runs the disturbed robot, beside the plan run open loop. Writes the run's tables,\n"
                    "control.csv and summary.json; with --runs N an ensemble (runs.csv, ensemble.json).",
        epilog=example_epilog(
            ("gaussopt track track_rough", "one closed-loop run, into runs/track_rough"),
            ("gaussopt track track_rough --runs 20 --seed 3", "20 disturbance realisations"),
            ("gaussopt track track_rough --plan fig8", "track the plan of an optimize folder")))
    tr.add_argument("problem", help="problem file with a target (and control) section, or a shipped problem name")
    tr.add_argument("--out", default=None, help="output folder (default: runs/<problem name>)")
    tr.add_argument("--plan", default=None, metavar="DIR",
                    help="use the plan of a previous `gaussopt optimize` folder instead of solving it")
    tr.add_argument("--controller", choices=CONTROLLERS, default=None, help="override control.kind")
    tr.add_argument("--solver", choices=SOLVERS, default=None, help="override control.solver (MPC)")
    tr.add_argument("--seed", type=int, default=None, metavar="S",
                    help="the seed of the disturbances and the state noise (default: the problem's, "
                         "else 0); with --runs, run k draws from a seed derived from (S, k)")
    tr.add_argument("--runs", type=int, default=None, metavar="N",
                    help="an ensemble of N realisations (writes runs.csv, ensemble.json, ensemble_errors.png)")
    tr.add_argument("--workers", type=int, default=None, metavar="W",
                    help="with --runs: parallel processes (default: the number of CPUs)")
    tr.add_argument("--no-plots", action="store_true", help="write the CSV and JSON files only")
    tr.add_argument("--report", action="store_true", help="then write report.html and report.md (one run)")
    tr.add_argument("--quiet", action="store_true", help="print nothing but errors")
    tr.set_defaults(handler=run)


def run(args) -> int:
    made: list = []  # the output folders made for the command
    try:
        return _run(args, made)
    except BadInput:  # found as the work began (a plan too large): no folder is left
        remove_empty_folders(made)
        raise


def _run(args, made: list) -> int:
    from dataclasses import replace

    from ..control.closed_loop import Tracker
    from ..control.judgement import PLAN_MISS_TOLERANCE_M, plan_miss_warning
    from ..control.plan import NominalModel, PlanError, horizon_tail, plan_from_folder
    from ..output.atomic import OutputError, prepare_output_dir
    from ..output.json_file import write_json
    from ..output.transaction import ResultFolder
    from ..problem import load_problem, resolve_problem
    from ..problem.schema import MAX_STEPS
    from ..problem.specs import ControlSpec, OptimizeSettings, nominal_problem, perturbed_sections

    if args.seed is not None and args.seed < 0:
        raise BadInput(f"--seed: expected a non-negative integer, got {args.seed}")
    if args.runs is None and args.workers is not None:
        raise BadInput("--workers goes with --runs N (an ensemble)")
    if args.runs is not None and args.runs < 1:
        raise BadInput(f"--runs: expected a positive integer, got {args.runs}")
    if args.workers is not None and args.workers < 1:
        raise BadInput(f"--workers: expected a positive integer, got {args.workers}")
    if args.runs is not None and args.report:
        raise BadInput("--report: a report is of one run; it does not go with --runs")
    problem = load_problem(resolve_problem(args.problem))
    if problem.target is None:
        raise BadInput(f"{problem.source}: target: missing: `track` needs a target section")
    control = problem.control or ControlSpec()
    if args.controller is not None:
        control = replace(control, kind=args.controller)
    if args.solver is not None:
        control = replace(control, solver=args.solver)
    out = output_folder(args.out, problem.name)
    made.extend(missing_folders(out))
    try:
        prepare_output_dir(out)
        folder = ResultFolder(out)  # a folder of its own, not the current one
    except OutputError as exc:
        raise BadInput(str(exc)) from None
    settings = problem.optimize or OptimizeSettings()
    left_out = perturbed_sections(problem)
    planned_for = f"the nominal robot (without {', '.join(left_out)})" if left_out else None

    with StopOnSignal() as stop, folder:
        nominal = NominalModel(nominal_problem(problem).robot, settings)
        plan = None
        if args.plan is not None:
            try:
                plan = plan_from_folder(args.plan, problem, nominal,
                                        horizon_tail(control.period, control.horizon, control.delay))
            except PlanError as exc:
                raise BadInput(str(exc)) from None
        line = LineInPlace(sys.stderr) if not args.quiet and sys.stderr.isatty() else None
        try:
            tracker = Tracker(problem, plan=plan, control=control, nominal=nominal, plan_progress=line)
        except PlanError as exc:  # a plan too large to hold
            raise BadInput(f"{problem.source}: {exc}") from None
        finally:
            if line is not None:
                line.close()
        if tracker.duration / tracker.dt > MAX_STEPS:  # a free-timing plan longer than a run may be
            raise BadInput(f"{problem.source}: simulation.dt: expected at most {MAX_STEPS:g} steps over the "
                           f"plan's {tracker.duration:.6g} s, got dt = {tracker.dt!r}")
        if tracker.plan_result is not None:
            tracker.plan_result.planned_for = planned_for
            tracker.plan_result.save(folder.path / "plan", plots=not args.no_plots)
        if not tracker.plan_ok:
            info = {"kind": "track", "name": problem.name, "source": problem.source, "status": "plan failed",
                    "success": False, "complete": False, "controller": control.kind, "plan": tracker.plan.info}
            write_json(folder.path / "summary.json", info)
            out = folder.settle(False)
            print(f"gaussopt: the plan failed: IPOPT {tracker.plan.info.get('status')}; see {out / 'plan'}",
                  file=sys.stderr)
            return EXIT_FAILURE
        if tracker.plan_miss > PLAN_MISS_TOLERANCE_M and not args.quiet:
            print(f"gaussopt: warning: {plan_miss_warning(tracker.plan_miss)}", file=sys.stderr)
        # a stop from here on ends the runs at once, as interrupted (the plan is written)
        if args.runs is not None:
            return _ensemble(args, problem, tracker, control, folder, stop)
        try:
            result = tracker.run(args.seed, out=folder.path, plots=not args.no_plots, should_stop=stop,
                                 progress=progress_printer(args.quiet))
        except OutputError as exc:  # a full disk, ...: a failure during the work
            out = folder.settle(False)
            print(f"gaussopt: {exc}; the outputs in {out} are incomplete", file=sys.stderr)
            return EXIT_FAILURE
        out = folder.settle(bool(result.summary().get("complete")), stop)
    return _report_run(args, problem, control, tracker, result, folder, out)


def _report_run(args, problem, control, tracker, result, folder, out: Path) -> int:
    """The lines and the exit code of one `track` run, once its outputs are in place."""
    from ..control.judgement import plan_miss_warning

    if folder.note is not None:
        print(f"gaussopt: note: {folder.note}", file=sys.stderr)
    info = result.summary()
    if not args.quiet:
        st = info["solve_time_s"]
        print(
            f"{problem.name}: {control.kind}{'/' + result.solver if result.solver else ''}, seed {result.seed}: "
            f"tracking rms {1e3 * result.closed.rms:.3g} mm, max {1e3 * result.closed.max:.3g} mm "
            f"(open loop rms {1e3 * result.open.rms:.3g} mm, max {1e3 * result.open.max:.3g} mm); "
            f"solve mean {1e3 * st['mean']:.3g} ms, p95 {1e3 * st['p95']:.3g} ms, max {1e3 * st['max']:.3g} ms, "
            f"{info['deadline_misses']} deadline misses -> {out}"
        )
        print(judgement_line(info["judgement"]))
    if args.report and result.closed_run is not None and result.closed_run.rows_total > 1:
        from .folders import write_report_of

        write_report_of(out, args.quiet)
    if result.status == "interrupted" or result.open_status == "interrupted":
        print(f"gaussopt: interrupted at t = {info.get('t_end', 0.0):.6g} s; partial results in {out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if folder.interrupted_late:  # a signal came while the outputs were written
        print(f'gaussopt: interrupted while the outputs were written; they are in {out}, marked '
              f'"complete": false', file=sys.stderr)
        return EXIT_INTERRUPTED
    if not args.quiet:
        for warning in info["judgement"]["warnings"]:
            if warning != plan_miss_warning(tracker.plan_miss):  # said before the loop
                print(f"gaussopt: warning: {warning}", file=sys.stderr)
    if result.status == "diverged":
        print(f"gaussopt: warning: the closed loop diverged: {result.message} (see {out / 'summary.json'})",
              file=sys.stderr)
        return EXIT_DIVERGED
    if not result.success:
        print(f"gaussopt: closed loop failed: {result.message} (rows so far are in {out})", file=sys.stderr)
        return EXIT_FAILURE
    if result.open_status != "completed":
        print(f"gaussopt: the open loop failed: {result.open_message} (rows so far are in {out})", file=sys.stderr)
        return EXIT_FAILURE
    return EXIT_OK


def _ensemble(args, problem, tracker, control, folder, stop) -> int:
    from ..control.ensemble import TrackEnsembleError, run_track_ensemble
    from ..runtime.progress import TextProgress

    bar = None if args.quiet else TextProgress()
    try:
        ens = run_track_ensemble(problem, tracker.plan, args.runs, seed=args.seed, workers=args.workers,
                                 control=control, solver=tracker.solver, should_stop=stop, progress=bar,
                                 nominal=tracker.nominal)
    except TrackEnsembleError as exc:
        raise BadInput(flag_message(exc)) from None
    finally:
        if bar is not None:
            bar.end()
    try:
        ens.write(folder.path, plots=not args.no_plots)
    except OSError as exc:  # a full disk, a figure that failed: ensemble.json says complete: false
        folder.fail("ensemble.json", {"kind": "track_ensemble", "name": problem.name, "status": "write failed",
                                      "message": str(exc), "runs": len(ens.runs)})
        out = folder.settle(False)
        print(f"gaussopt: cannot write the ensemble's outputs: {exc}; what was written is in {out}",
              file=sys.stderr)
        return EXIT_FAILURE
    out = folder.settle(bool(ens.complete), stop, "ensemble.json")
    if folder.note is not None:
        print(f"gaussopt: note: {folder.note}", file=sys.stderr)
    info = ens.summary()
    if not args.quiet:
        d = info["distributions"]
        print(
            f"{problem.name}: {len(ens.runs)} closed-loop runs ({control.kind}, seed {ens.seed}, "
            f"{ens.workers} worker{'s' if ens.workers > 1 else ''}) in {ens.wall_time_s:.2f} s: "
            f"rms median {1e3 * d['rms_m']['p50']:.3g} mm, p95 {1e3 * d['rms_m']['p95']:.3g} mm; open loop "
            f"median {1e3 * d['open_loop_rms_m']['p50']:.3g} mm; {info['diverged']} diverged -> {out}"
        )
    if ens.status == "workers_failed":
        print(f"gaussopt: the worker processes kept dying; stopped after {len(ens.runs)} of {ens.requested} runs, "
              f"the finished runs are in {out} (ensemble.json says \"complete\": false)", file=sys.stderr)
        return EXIT_FAILURE
    if not ens.complete:
        print(f"gaussopt: interrupted after {len(ens.runs)} of {ens.requested} runs; results so far in {out}",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    if folder.interrupted_late:  # a signal came while the outputs were written
        print(f'gaussopt: interrupted while the outputs were written; they are in {out}, marked '
              f'"complete": false', file=sys.stderr)
        return EXIT_INTERRUPTED
    failed = [r for r in ens.runs if not r.success and r.status != "diverged"]
    if failed:
        r = failed[0]
        print(f"gaussopt: {len(failed)} of {len(ens.runs)} runs failed; the first, run {r.index} "
              f"(seed {r.seed}): {r.status}: {r.message} (see {out / 'runs.csv'})", file=sys.stderr)
        return EXIT_FAILURE
    diverged = [r for r in ens.runs if r.status == "diverged"]
    if diverged:
        r = diverged[0]
        print(f"gaussopt: warning: {len(diverged)} of {len(ens.runs)} closed loops diverged; the first, run "
              f"{r.index} (seed {r.seed}): {r.message} (see {out / 'runs.csv'})", file=sys.stderr)
        return EXIT_DIVERGED
    return EXIT_OK


def judgement_line(j: dict) -> str:
    """The printed line of a run's ``judgement`` (:func:`gaussopt.control.judgement.judge`)."""
    dm = j["deadline_misses"]
    return (f"  judged {j['verdict']}: rms {j['rms_vs_open_loop']:.3g} x the open loop's, final error "
            f"{1e3 * j['final_error_m']:.3g} mm, {100 * j['time_at_voltage_bound']:.3g} % of the time at the "
            f"voltage bound, {j['qp_failures']} QP failures, {dm['count']} of {dm['periods']} deadlines missed "
            f"(p95 {1e3 * dm['p95_s']:.3g} ms, max {1e3 * dm['max_s']:.3g} ms, period {1e3 * dm['period_s']:.3g} ms), "
            f"plan misses its target by {1e3 * j['plan_miss_m']:.3g} mm")
