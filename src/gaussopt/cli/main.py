"""The ``gaussopt`` command. Thin: it parses, loads, calls the library and writes.

Exit codes: 0 ok, 2 bad input, 3 solver or simulation failure, 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_FAILURE = 3
EXIT_INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    """argparse whose usage errors exit with the bad-input code."""

    def error(self, message):  # pragma: no cover - exercised through main()
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="gaussopt", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sim = sub.add_parser("simulate", help="simulate a problem's voltage schedule")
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
    sim.add_argument("--scheduler", default=None, metavar="ADDRESS",
                     help="with --runs: run on the Dask cluster at ADDRESS (tcp://host:port); "
                          "needs the dask extra")

    opt = sub.add_parser("optimize", help="optimise the voltages that follow a problem's target")
    opt.add_argument("problem", help="problem file with a target section, or a shipped problem name")
    opt.add_argument("--out", default=None, help="output folder (default: runs/<problem name>)")
    opt.add_argument("--intervals", type=int, default=None, help="override optimize.intervals")
    opt.add_argument("--scheme", choices=("legendre", "radau", "hermite_simpson"), default=None,
                     help="override optimize.scheme")
    opt.add_argument("--degree", type=int, default=None, help="override optimize.degree")
    opt.add_argument("--warm-start", default=None,
                     help="start from a previous output folder (its trajectory.csv and voltages.csv)")
    opt.add_argument("--no-plots", action="store_true", help="write the CSV and JSON files only")
    opt.add_argument("--verbose", action="store_true", help="one line per IPOPT iteration")
    opt.add_argument("--quiet", action="store_true", help="print nothing but errors")

    val = sub.add_parser("validate", help="check problem files without running them")
    val.add_argument("problems", nargs="+", help="problem files or shipped problem names")

    rep = sub.add_parser("report", help="write report.html and report.md for a run folder")
    rep.add_argument("run", help="a run folder written by `gaussopt simulate --out`")
    rep.add_argument("--quiet", action="store_true", help="print nothing but errors")

    ani = sub.add_parser("animate", help="write an animation of a run folder (animation.gif)")
    ani.add_argument("run", help="a run folder written by `gaussopt simulate --out`")
    ani.add_argument("--fps", type=float, default=20.0, help="frames per second (default: 20)")
    ani.add_argument("--duration", type=float, default=None,
                     help="length of the video [s] (default: real time, sped up to fit --max-frames)")
    ani.add_argument("--max-frames", type=int, default=200, help="most frames (default: 200)")
    ani.add_argument("--format", choices=("gif", "mp4"), default=None,
                     help="gif (Pillow) or mp4 (needs ffmpeg); default: from --out, else gif")
    ani.add_argument("--out", default=None, help="output file (default: RUN/animation.FORMAT)")
    ani.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return ap


def _progress_printer(quiet: bool):
    if quiet or not sys.stderr.isatty():
        return None

    def show(frac: float) -> None:
        sys.stderr.write(f"\r  simulating {100 * frac:5.1f} %")
        if frac >= 1.0:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return show


def _simulate(args) -> int:
    if args.runs is not None:
        return _ensemble(args)
    if args.workers is not None or args.scheduler is not None:
        raise _BadInput("--workers and --scheduler go with --runs N (an ensemble)")
    if args.seed is not None and args.seed < 0:
        raise _BadInput(f"--seed: expected a non-negative integer, got {args.seed}")
    from ..problem import load_problem, resolve_problem
    from ..simulation.run import run_problem

    problem = load_problem(resolve_problem(args.problem))
    if problem.voltages is None:
        raise _BadInput(f"{problem.source}: voltages: missing: `simulate` needs a voltage schedule and a simulation section")
    out = Path(args.out) if args.out else Path("runs") / problem.name
    out.mkdir(parents=True, exist_ok=True)
    with _StopOnSignal() as stop:
        outcome = run_problem(problem, out, plots=not args.no_plots, seed=args.seed,
                              progress=_progress_printer(args.quiet), should_stop=stop)
    result, info = outcome.result, outcome.summary
    if not args.quiet:
        f = info["final_state"]
        print(
            f"{problem.name}: {result.steps} steps in {result.wall_time_s:.2f} s; "
            f"final x = {f.get('x', float('nan')):.4f} m, y = {f.get('y', float('nan')):.4f} m, "
            f"psi = {f.get('psi', float('nan')):.4f} rad, V = {f.get('V', float('nan')):.4f} m/s -> {out}"
        )
    if args.report and result.rows_total > 1:
        _write_report(out, args.quiet)
    if result.status == "interrupted":
        print(f"gaussopt: interrupted at t = {info['t_end']:.6g} s; partial results in {out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if not result.success:
        print(f"gaussopt: simulation failed: {result.message} (rows so far are in {out})", file=sys.stderr)
        return EXIT_FAILURE
    return EXIT_OK


def _ensemble(args) -> int:
    """``simulate --runs N``: an ensemble of seeded realisations (gaussopt.ensemble)."""
    from ..problem import resolve_problem
    from ..simulation.ensemble import EnsembleError, TextProgress, run_ensemble, write_outputs

    if args.report:
        raise _BadInput("--report: a report is of one run; it does not go with --runs")
    try:
        ens = run_ensemble(resolve_problem(args.problem), args.runs, seed=args.seed, workers=args.workers,
                           scheduler=args.scheduler, progress=None if args.quiet else TextProgress())
    except EnsembleError as exc:
        raise _BadInput(str(exc)) from None
    out = Path(args.out) if args.out else Path("runs") / ens.name
    write_outputs(ens, out, plots=not args.no_plots)
    failed = [r for r in ens.runs if not r.success]
    if not args.quiet:
        where = (f"{ens.workers} Dask worker(s) at {ens.scheduler}" if ens.scheduler
                 else f"{ens.workers} worker processes" if ens.workers > 1 else "1 process")
        print(
            f"{ens.name}: {len(ens.runs)} runs (seed {ens.seed}) on {where} in "
            f"{ens.wall_time_s:.2f} s ({len(ens.runs) / max(ens.wall_time_s, 1e-9):.3g} runs/s), "
            f"{len(failed)} failed -> {out}"
        )
    if failed:
        r = failed[0]
        print(f"gaussopt: {len(failed)} of {len(ens.runs)} runs failed; the first, run {r.index} "
              f"(seed {r.seed}): {r.status}: {r.message} (see {out / 'runs.csv'})", file=sys.stderr)
        return EXIT_FAILURE
    return EXIT_OK


def _validate(args) -> int:
    from ..problem import DESCRIBE_UNITS, ProblemError, describe, load_problem, resolve_problem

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
    return code


def _write_report(run_dir: Path, quiet: bool) -> None:
    from ..output.report import ReportError, write_report

    try:
        rep = write_report(run_dir)
    except ReportError as exc:
        raise _BadInput(str(exc)) from None
    if not quiet:
        print(f"report: {rep.html} and {rep.markdown.name} ({rep.wall_time_s:.2f} s)")


def _report(args) -> int:
    _write_report(Path(args.run), args.quiet)
    return EXIT_OK


def _animate(args) -> int:
    from ..output.scene import AnimationError, load_run

    fmt = args.format
    if fmt is None:
        fmt = "mp4" if args.out and Path(args.out).suffix.lower() == ".mp4" else "gif"
    try:
        from ..output.animation import write_animation

        run = load_run(args.run)
        res = write_animation(run, args.out, fps=args.fps, duration=args.duration,
                              max_frames=args.max_frames, fmt=fmt)
    except AnimationError as exc:
        raise _BadInput(str(exc)) from None
    if not args.quiet:
        for note in run.notes:
            print(f"animate: note: {note}", file=sys.stderr)
        print(
            f"animation: {res.path} ({res.n_frames} frames at {res.fps:.3g} fps, "
            f"{res.video_duration_s:.3g} s, {res.speedup:.2g}x real time, "
            f"{res.bytes / 1e6:.2f} MB, {res.wall_time_s:.2f} s)"
        )
    return EXIT_OK


def _optimize(args) -> int:
    from ..optimal import OptimizeError, Optimizer
    from ..output.folders import FolderError, read_warm_start
    from ..problem import load_problem, resolve_problem

    problem = load_problem(resolve_problem(args.problem))
    if problem.target is None:
        raise _BadInput(f"{problem.source}: target: missing: `optimize` needs a target section")
    overrides = {k: v for k, v in (("intervals", args.intervals), ("scheme", args.scheme),
                                   ("degree", args.degree)) if v is not None}
    if "intervals" in overrides and overrides["intervals"] < 1:
        raise _BadInput(f"--intervals: expected a positive integer, got {args.intervals}")
    if "degree" in overrides and not 1 <= overrides["degree"] <= 9:
        raise _BadInput(f"--degree: expected an integer in [1, 9], got {args.degree}")
    out = Path(args.out) if args.out else Path("runs") / problem.name
    progress = None
    if args.verbose:
        progress = lambda line: print(line, file=sys.stderr, flush=True)  # noqa: E731
    elif not args.quiet and sys.stderr.isatty():
        progress = LineInPlace(sys.stderr)
    try:
        warm = read_warm_start(args.warm_start) if args.warm_start else None
        opt = Optimizer(problem, overrides=overrides, progress=progress)
        w0 = opt.guess_from_run(warm) if warm is not None else None
        result = opt.solve(w0=w0)
    except (OptimizeError, FolderError) as exc:
        raise _BadInput(str(exc)) from None
    finally:
        if isinstance(progress, LineInPlace):
            progress.close()
    result.save(out, plots=not args.no_plots)
    info = result.summary()
    if not args.quiet:
        rp = "n/a" if info["replay_max_deviation_m"] is None else f"{1e3 * info['replay_max_deviation_m']:.3g} mm"
        print(
            f"{problem.name}: {result.status} in {result.iterations} iterations, "
            f"{result.solve_time_s:.2f} s; objective {result.objective:.6g}; tracking max "
            f"{1e3 * info['max_tracking_error_m']:.3g} mm, rms {1e3 * info['rms_tracking_error_m']:.3g} mm; "
            f"replay {rp} -> {out}"
        )
    if not result.success:
        mv = result.most_violated
        where = (f"{mv.get('group')} of {mv.get('component')} in interval {mv.get('interval')} "
                 f"(t = {mv.get('t_s', float('nan')):.4g} s), violation {mv.get('violation_si', float('nan')):.3g} "
                 f"{mv.get('unit', '')}"
                 if "interval" in mv else f"{mv.get('group', 'none')}")
        print(f"gaussopt: IPOPT failed: {result.status}; most violated: {where}; hint: {result.hint}; "
              f"the best iterate is in {out}", file=sys.stderr)
        return EXIT_FAILURE
    return EXIT_OK


class LineInPlace:
    """The optimiser's progress on a terminal: each line (a stage, an IPOPT iteration)
    redrawn in place of the last one, and a newline at the end."""

    def __init__(self, stream):
        self.stream = stream
        self.width = 0
        self.stage = ""

    def __call__(self, line: str) -> None:
        words = line.split()
        if words and words[0] == "stage":  # kept in front of the iterations that follow
            self.stage = " ".join(words[:2]).rstrip(":") + ", "
        text = "optimizing: " + self.stage + " ".join(words)
        self.stream.write("\r  " + text.ljust(self.width))
        self.width = max(self.width, len(text))
        self.stream.flush()

    def close(self) -> None:
        if self.width:
            self.stream.write("\n")
            self.stream.flush()
            self.width = 0


class _BadInput(Exception):
    pass


class _StopOnSignal:
    """While active, SIGINT and SIGTERM ask the run to stop between steps (it then keeps
    its rows and ends as interrupted) instead of raising inside a write."""

    def __init__(self):
        self.flag = False
        self._old = {}

    def __call__(self) -> bool:
        return self.flag

    def _handler(self, signum, frame):  # noqa: ARG002
        if self.flag:  # a second signal: stop at once
            raise KeyboardInterrupt
        self.flag = True

    def __enter__(self):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc):
        import signal

        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (without the program name); return the exit code."""
    from ..model.qp import QPError
    from ..problem import ProblemError
    from ..simulation.simulator import SimulationError

    args = _parser().parse_args(argv)
    try:
        if args.command == "simulate":
            return _simulate(args)
        if args.command == "validate":
            return _validate(args)
        if args.command == "optimize":
            return _optimize(args)
        if args.command == "report":
            return _report(args)
        if args.command == "animate":
            return _animate(args)
    except (ProblemError, _BadInput) as exc:
        print(f"gaussopt: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (SimulationError, QPError) as exc:
        print(f"gaussopt: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print("gaussopt: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_BAD_INPUT


def run() -> None:  # pragma: no cover - the console-script entry point
    sys.exit(main(sys.argv[1:]))
