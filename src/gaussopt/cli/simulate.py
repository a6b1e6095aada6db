"""``gaussopt simulate``: one run of a problem's voltage schedule, or an ensemble of
seeded realisations of its disturbances (``--runs N``)."""

from __future__ import annotations

import argparse
import contextlib
import gc
import shutil
import sys
from pathlib import Path

from .common import example_epilog, output_folder
from .common import (
    EXIT_FAILURE,
    EXIT_INTERRUPTED,
    EXIT_OK,
    BadInput,
    StopOnSignal,
    flag_message,
    missing_folders,
    progress_printer,
    remove_empty_folders,
)
from .folders import write_report_of


def add_parser(sub) -> None:
    sim = sub.add_parser(
        "simulate", help="simulate a problem's voltage schedule",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Simulate the robot under the problem's voltage schedule: one quadratic program\n"
                    "per time step (Gauss's principle), with the constraint reactions from its\n"
                    "multipliers. Writes trajectory.csv, reactions.csv, summary.json and figures;\n"
                    "with --runs N an ensemble of seeded disturbance realisations.",
        epilog=example_epilog(
            ("gaussopt simulate seed_turn --report", "one run, into runs/seed_turn, with report.html"),
            ("gaussopt simulate rough_road --runs 100 --seed 3", "an ensemble of 100 seeded roads")))
    sim.add_argument("problem", nargs="?", default=None,
                     help="problem file, or the name of a shipped problem (default: seed_turn)")
    sim.add_argument("--out", default=None, help="output folder (default: runs/<problem name>)")
    sim.add_argument("--no-plots", action="store_true", help="write the CSV and JSON files only")
    sim.add_argument("--quiet", action="store_true", help="print nothing but errors")
    sim.add_argument("--report", action="store_true",
                     help="then write report.html and report.md into the output folder")
    sim.add_argument("--runs", type=int, default=None, metavar="N",
                     help="run an ensemble of N seeded realisations of the disturbances "
                          "(writes runs.csv, ensemble.csv, ensemble.json and band plots)")
    sim.add_argument("--seed", type=int, default=None, metavar="S",
                     help="the seed of the random disturbances (default: the problem's seed, else "
                          "0); with --runs, run k draws from a seed derived from (S, k)")
    sim.add_argument("--workers", type=int, default=None, metavar="W",
                     help="with --runs: parallel processes (default: the number of CPUs)")
    sim.add_argument("--format", default=None, choices=("csv", "parquet"),
                     help="the tables' format: csv (default) or parquet (trajectory.parquet, "
                          "reactions.parquet: the same columns); default: the problem's output.format")
    sim.add_argument("--every", type=int, default=None, metavar="K",
                     help="keep every K-th row (and the last) in the tables; the peaks and the energy "
                          "balance still come from every step (default: the problem's output.every, else 1)")
    sim.add_argument("--scheduler", default=None, metavar="ADDRESS",
                     help="with --runs: run on the Dask cluster at ADDRESS (tcp://host:port); "
                          "needs the dask extra")
    sim.add_argument("--peak-window", default=None, metavar="WINDOW",
                     help="with --runs: where in each run the peaks are taken: disturbed (default: from "
                          "where the run's disturbance first acts), all, or T0:T1 [s]")
    sim.add_argument("--worker-timeout", type=float, default=None, metavar="SECONDS",
                     help="with --scheduler: stop (exit 3, keeping the finished runs) when the cluster "
                          "has had no worker for this long (default: 60)")
    sim.set_defaults(handler=run)


def run(args) -> int:
    if args.runs is not None:
        if args.format is not None or args.every is not None:
            raise BadInput("--format and --every are for one run: an ensemble writes runs.csv and ensemble.csv")
        return _ensemble(args)
    if any(v is not None for v in (args.workers, args.scheduler, args.peak_window, args.worker_timeout)):
        raise BadInput("--workers, --scheduler, --peak-window and --worker-timeout go with --runs N (an ensemble)")
    if args.seed is not None and args.seed < 0:
        raise BadInput(f"--seed: expected a non-negative integer, got {args.seed}")
    if args.every is not None and args.every < 1:
        raise BadInput(f"--every: expected a positive integer K (keep every K-th row), got {args.every}")
    from ..output.figure_process import figures_forked

    # forked first, while this process has one thread: it imports matplotlib meanwhile
    with figures_forked(not args.no_plots) as figures:
        return _one_run(args, figures)


def _one_run(args, figures) -> int:
    """`simulate` of one run (``figures``: the process that draws its figures, or None)."""
    with _setting_up():
        from ..output.atomic import OutputError, format_bytes, prepare_output_dir
        from ..output.tables import import_writers
        from ..problem import load_problem, resolve_problem
        from ..simulation.result import estimate_output, output_settings
        from ..simulation.run import run_problem

        problem = load_problem(resolve_problem(args.problem))
        import_writers(output_settings(problem, args.format, args.every)[0])
    if problem.voltages is None:
        raise BadInput(f"{problem.source}: voltages: missing: `simulate` needs a voltage schedule and a simulation section")
    out = output_folder(args.out, problem.name)
    made = missing_folders(out)
    try:  # before any work: a bad --out costs nothing
        prepare_output_dir(out)
    except OutputError as exc:
        raise BadInput(f"--out {exc}") from None
    size = estimate_output(problem, args.format, args.every)
    free = shutil.disk_usage(out).free
    if size.bytes > free:  # refused: the folders made for it go again
        remove_empty_folders(made)
        raise BadInput(_too_big(out, size, free, problem))
    if not args.quiet:
        print(f"{problem.name}: {size.describe()} -> {out}")
    from ..output.transaction import ResultFolder

    try:
        folder = ResultFolder(out)
    except OutputError as exc:
        raise BadInput(f"--out {exc}") from None
    try:
        with folder, StopOnSignal() as stop:
            # the command's handler takes the signals (the run polls it; its progress line is
            # closed as interrupted), so the run's own deferral is not needed
            outcome = run_problem(problem, folder.path, plots=not args.no_plots, seed=args.seed, fmt=size.fmt,
                                  every=size.every, progress=progress_printer(args.quiet), should_stop=stop,
                                  catch_signals=False, figures=figures)
            out = folder.settle(outcome.summary["status"] == "completed", stop)
    except OutputError as exc:  # the first summary.json or a table's file could not be made
        print(f"gaussopt: {folder.rename_in(str(exc))}; {format_bytes(shutil.disk_usage(out.parent).free)} free "
              f"there; the run did not start",
              file=sys.stderr)
        return EXIT_FAILURE
    except MemoryError:
        print(f"gaussopt: out of memory{_memory_limit()}; the outputs in {folder.final} are incomplete "
              f"(summary.json says \"complete\": false)", file=sys.stderr)
        return EXIT_FAILURE
    result, info = outcome.result, outcome.summary
    status = info["status"]
    if folder.note is not None:
        print(f"gaussopt: note: {folder.note}", file=sys.stderr)
    if not args.quiet:
        f = info.get("final_state") or {}
        print(
            f"{problem.name}: {result.steps} steps in {result.wall_time_s:.2f} s; "
            f"final x = {f.get('x', float('nan')):.4f} m, y = {f.get('y', float('nan')):.4f} m, "
            f"psi = {f.get('psi', float('nan')):.4f} rad, V = {f.get('V', float('nan')):.4f} m/s -> {out}"
        )
    if not args.quiet:
        for warning in info.get("warnings", []):
            print(f"gaussopt: warning: {folder.rename_in(warning)}", file=sys.stderr)
    if args.report and status == "completed" and result.rows_total > 1:
        write_report_of(out, args.quiet)
    if folder.interrupted_late:  # a signal while the outputs were written
        print(f'gaussopt: interrupted while the outputs were written; they are in {out}, marked '
              f'"complete": false', file=sys.stderr)
        return EXIT_INTERRUPTED
    if status == "interrupted":
        print(f"gaussopt: interrupted at t = {info['t_end']:.6g} s; partial results in {out} "
              f"(summary.json: \"complete\": false)", file=sys.stderr)
        return EXIT_INTERRUPTED
    if status != "completed":
        if not result.success and info["message"] == result.message:
            print(f"gaussopt: simulation failed: {result.message} (rows so far are in {out})", file=sys.stderr)
        else:
            print(f"gaussopt: {folder.rename_in(info['message'])}", file=sys.stderr)
        return EXIT_FAILURE
    return EXIT_OK


@contextlib.contextmanager
def _setting_up():
    """The imports and the problem's loading, with the cyclic garbage collector off: they
    make hundreds of thousands of objects that live as long as the process, and the
    collections they would trigger (80 of them, 15 to 20 ms: 6 % of a short run) find
    nothing. Then those objects are put out of its reach (:func:`gc.freeze`), and what the
    run makes is collected as usual."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        gc.freeze()
        if enabled:
            gc.enable()


def _memory_limit() -> str:
    """`` (the address space is limited to N MB: ulimit -v)`` when it is."""
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    except (ImportError, OSError, ValueError):  # pragma: no cover
        return ""
    if soft == resource.RLIM_INFINITY:
        return ""
    return f" (the address space is limited to {soft / 2**20:.0f} MB: ulimit -v)"


def _too_big(out: Path, size, free: int, problem) -> str:
    """The one-line refusal of a run whose tables would not fit, with the way out."""
    from ..output.atomic import format_bytes
    from ..simulation.result import estimate_output

    hint = []
    k = size.every
    while True:  # the smallest power-of-ten decimation that fits
        k *= 10
        smaller = estimate_output(problem, size.fmt, k)
        if smaller.bytes <= free or smaller.rows <= 2:
            break
    if smaller.bytes <= free:
        hint.append(f"--every {k} keeps {smaller.rows:,} rows, about {format_bytes(smaller.bytes)}")
    if size.fmt == "csv":
        pq = estimate_output(problem, "parquet", size.every)
        hint.append(f"--format parquet takes about {format_bytes(pq.bytes)}")
    way_out = f" ({'; '.join(hint)})" if hint else ""
    return (f"--out {out}: the run would write {size.describe()}, but only {format_bytes(free)} "
            f"are free there{way_out}")


def _ensemble(args) -> int:
    """``simulate --runs N``: an ensemble of seeded realisations
    (:mod:`gaussopt.simulation.ensemble`). The output folder is checked before the work;
    SIGINT and SIGTERM stop the workers and keep the finished runs (exit 130); a Dask
    cluster with no worker left for ``--worker-timeout`` seconds ends it the same way, with
    exit 3."""
    import importlib
    import threading

    from ..output.atomic import OutputError, prepare_output_dir
    from ..output.transaction import ResultFolder
    from ..problem import resolve_problem
    from ..runtime.memory import available_cpus
    from ..simulation.ensemble import EnsembleError, check_arguments, check_memory, load_ensemble_problem
    from ..simulation.realisation import PeakWindow, spectra_del_columns
    from ..simulation.reduction import band_times

    if args.report:
        raise BadInput("--report: a report is of one run; it does not go with --runs")
    if args.worker_timeout is not None and args.scheduler is None:
        raise BadInput("--worker-timeout goes with --scheduler (a Dask cluster)")
    timeout = 60.0 if args.worker_timeout is None else args.worker_timeout
    try:
        check_arguments(args.runs, args.seed, args.workers, timeout)
        window = PeakWindow() if args.peak_window is None else _peak_window(args.peak_window)
        path = resolve_problem(args.problem)
        problem = load_ensemble_problem(path)
        check_memory(args.runs, len(band_times(problem.simulation.duration, problem.simulation.dt)))
    except EnsembleError as exc:
        raise BadInput(flag_message(exc)) from None
    out = output_folder(args.out, problem.name)
    made = missing_folders(out)
    try:
        prepare_output_dir(out)
        ResultFolder(out)  # a folder of its own (not the current one), before the work
    except OutputError as exc:
        remove_empty_folders(made)
        raise BadInput(str(exc)) from None
    from ..output.figure_process import figures_forked

    # forked first, while this process has one thread: it imports matplotlib while the runs
    # run, and draws the three figures at once at the end
    with figures_forked(not args.no_plots) as figures:
        if figures is None and not args.no_plots and args.runs > 1 and (
                args.scheduler is not None or (args.workers or available_cpus()) > 1):
            # this process waits while the workers run: it imports matplotlib meanwhile
            threading.Thread(target=importlib.import_module, args=("gaussopt.output.figures.run",), daemon=True).start()
        try:
            return _ensemble_run(args, path, out, window, timeout, figures, spectra_del_columns(problem))
        except BadInput:  # found as the work began (a scheduler not reached): no folder is left
            remove_empty_folders(made)
            raise


def _peak_window(text: str):
    """The ``--peak-window`` of the command line."""
    from ..simulation.realisation import PeakWindow

    try:
        return PeakWindow.parse(text)
    except ValueError as exc:
        raise BadInput(f"--peak-window: {exc}") from None


def _ensemble_run(args, path, out, window, timeout, figures, del_columns=()) -> int:
    """The ensemble of :func:`_ensemble`, its outputs and its exit code (``figures``: the
    process that draws its figures, or None; ``del_columns``: the runs' DEL columns of the
    journal)."""
    from ..output.transaction import ResultFolder
    from ..runtime.progress import TextProgress
    from ..simulation.ensemble import EnsembleError, run_ensemble
    from ..simulation.ensemble_journal import RunJournal
    from ..simulation.ensemble_result import write_outputs

    bar = None if args.quiet else TextProgress()
    failure = None
    with ResultFolder(out) as folder, StopOnSignal() as stop:
        journal = RunJournal(folder.path, del_columns)  # the finished runs, on disk as they arrive
        try:
            ens = run_ensemble(path, args.runs, seed=args.seed, workers=args.workers, scheduler=args.scheduler,
                               progress=bar, should_stop=stop, window=window, worker_timeout=timeout,
                               on_run=journal.add)
        except EnsembleError as exc:
            journal.close(remove=True)
            raise BadInput(flag_message(exc)) from None
        finally:
            if bar is not None:
                bar.end()
        try:
            write_outputs(ens, folder.path, plots=not args.no_plots, figures=figures)
        except OSError as exc:  # no runs.csv or figure is left without an ensemble.json
            failure = exc
            journal.close(remove=False)
            folder.fail("ensemble.json", {"kind": "ensemble", "name": ens.name, "status": "write failed",
                                          "message": str(exc), "runs": len(ens.runs)})
        else:
            journal.close(remove=True)
        try:
            out = folder.settle(failure is None and bool(ens.complete), stop, "ensemble.json")
        except OSError as exc:
            failure = failure or exc
    if folder.note is not None:
        print(f"gaussopt: note: {folder.note}", file=sys.stderr)
    if failure is not None:
        print(f"gaussopt: cannot write the ensemble's outputs: {folder.rename_in(str(failure))}; what was "
              f"written, the finished runs among it ({journal.path.name}), is in {folder.final}", file=sys.stderr)
        return EXIT_FAILURE
    failed = [r for r in ens.runs if not r.success]
    if not args.quiet:
        where = (f"{ens.workers} Dask worker(s) at {ens.scheduler}" if ens.scheduler
                 else f"{ens.workers} worker processes" if ens.workers > 1 else "1 process")
        print(
            f"{ens.name}: {len(ens.runs)} of {ens.requested} runs (seed {ens.seed}) on {where} in "
            f"{ens.wall_time_s:.2f} s ({len(ens.runs) / max(ens.wall_time_s, 1e-9):.3g} runs/s), "
            f"{len(failed)} failed -> {out}"
        )
    if ens.status == "interrupted":
        print(f"gaussopt: interrupted after {len(ens.runs)} of {ens.requested} runs; the finished runs are in "
              f"{out} (ensemble.json says \"complete\": false)", file=sys.stderr)
        return EXIT_INTERRUPTED
    if ens.status in ("no_workers", "workers_failed", "scheduler_lost"):
        print(f"gaussopt: {ens.message}; stopped after {len(ens.runs)} of {ens.requested} runs, the finished "
              f"runs are in {out} (ensemble.json says \"complete\": false)", file=sys.stderr)
        return EXIT_FAILURE
    if failed:
        r = failed[0]
        print(f"gaussopt: {len(failed)} of {len(ens.runs)} runs failed; the first, run {r.index} "
              f"(seed {r.seed}): {r.status}: {r.message} (see {out / 'runs.csv'})", file=sys.stderr)
        return EXIT_FAILURE
    if folder.interrupted_late:  # a signal while the outputs were written
        print(f'gaussopt: interrupted while the outputs were written; they are in {out}, marked '
              f'"complete": false', file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_OK
