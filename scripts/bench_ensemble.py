#!/usr/bin/env python
"""Ensemble throughput: aggregate steps per second of the whole command
``gaussopt simulate rough_road --runs N --workers W`` (1000 seeded rough-road runs of 5 s at
dt = 1 ms, with their reactions and peaks), for W = 1 and 2, against baselines measured in
the same run.

What is timed:

- ``command``: the whole process as a user starts it (interpreter start, imports, starting
  the workers, every run, writing runs.csv, ensemble.csv, ensemble.json and the three
  figures), wall clock and CPU time (user + system of the process and its workers), best
  and median of ``--repeats``; with ``--baseline SRC`` the same command of another source
  tree (a checkout's ``src``) is timed in turn with this one, repeat by repeat, and the
  ratios of the steps/s, best and median, are printed;
- ``stepping floor``: one process calling ``Simulator.run`` on one realisation after another
  (stepping only: no set-up, no reactions, nothing written); its steps/s times W is what W
  workers could reach if a run cost nothing but its steps;
- ``ceiling``: what no code around the step could beat here: the compiled road loop alone
  (the step loop of one realisation called on its road window, chunk after chunk: no
  set-up, no events, no reactions, no reduction) in 1 and in W processes at once, their
  summed steps/s; and the fixed cost of the command (``--runs W``: one run a worker). The
  ceiling of W workers is the ensemble's steps over that fixed cost plus the steps at the
  W processes' summed loop rate;
- ``per run``: where a run's time goes in a worker (median over ``--profile-runs`` runs in
  this process): set-up of the realisation, stepping (from the shared start where the run
  may resume from it, :mod:`gaussopt.simulation.shared_start`), the row reactions, the
  reduction to bands and peaks.

The compile cache is warmed before any clock starts. The script checks that
``ensemble.csv`` is byte-identical for every worker count. The machine is shared: read the
ratios, which are measured side by side, rather than the absolute rates; the CPU time per
run is printed too (other processes stretch wall times, not CPU times).

Run from the repository root::

    OMP_NUM_THREADS=1 PYTHONPATH=src python scripts/bench_ensemble.py              # 1000 runs
    OMP_NUM_THREADS=1 PYTHONPATH=src python scripts/bench_ensemble.py --runs 200 --repeats 3
    ... --workers 1,2,4 --json bench_ensemble.json
    ... --workers 2 --no-plots --repeats 5 --baseline ../main/src   # against another tree
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
try:
    import gaussopt  # noqa: F401
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(HERE.parent / "src"))

import numpy as np

from gaussopt.problem import load_problem, resolve_problem
from gaussopt.simulation import ensemble, realisation
from gaussopt.simulation.reactions import ensemble_columns
from gaussopt.simulation.shared_start import run_realisation_rows


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _env(src: str | None = None) -> dict[str, str]:
    env = dict(os.environ)
    src = str(HERE.parent / "src") if src is None else src
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("MPLBACKEND", "Agg")
    return env


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def command(problem: str, runs: int, workers: int, seed: int, out: Path, plots: bool = True,
            src: str | None = None) -> tuple[float, float]:
    """(wall time, CPU time) [s] of the whole ``gaussopt simulate PROBLEM --runs ...``
    process (``src``: the source tree to run, default this checkout's)."""
    args = [sys.executable, "-m", "gaussopt", "simulate", problem, "--runs", str(runs), "--workers", str(workers),
            "--seed", str(seed), "--out", str(out), "--quiet"] + ([] if plots else ["--no-plots"])
    t0, c0 = time.perf_counter(), _children_cpu()
    proc = subprocess.run(args, env=_env(src), capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(args)}: exit {proc.returncode}: {proc.stderr.strip()}")
    return wall, cpu


def stepping_floor(problem, seeds: list[int]) -> tuple[float, float]:
    """(steps/s, CPU s per run) of ``Simulator.run`` alone, one realisation after another."""
    sims = [realisation.make_realisation(problem, s) for s in seeds]
    sim0, change0 = sims[0]
    sim0.run(problem.initial, problem.voltages, problem.simulation.duration, problem.simulation.dt,
             load_change=change0)  # warm
    steps, cpu0, t0 = 0, time.process_time(), time.perf_counter()
    for sim, change in sims:
        res = sim.run(problem.initial, problem.voltages, problem.simulation.duration, problem.simulation.dt,
                      load_change=change)
        steps += res.steps
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    return steps / wall, cpu / len(sims)


def loop_rate(problem_path: str, seconds: float) -> float:
    """Steps/s of the compiled road loop alone in this process: one realisation's step loop
    called on its road window, CHUNK steps a call, for about ``seconds``."""
    from gaussopt.model.graph import NPOWER
    from gaussopt.model.loop import LOOP_WINDOW
    from gaussopt.simulation.steploop import CHUNK

    problem = load_problem(problem_path)
    sim, change = realisation.make_realisation(problem, ensemble.realisation_seed(0, 0))
    res = sim.run(problem.initial, problem.voltages, problem.simulation.duration, problem.simulation.dt,
                  load_change=change)  # (loads the loop, and gives a state in motion)
    loop = sim.loop_for(sim.robot, sim.p)
    if sim.road is None:
        raise SystemExit(f"{problem_path}: the ceiling is measured on a road problem")
    win = sim.road.window(0.0, LOOP_WINDOW, 0.875)
    k = len(res.t) // 2  # a state in motion, its road state at the window's start
    x, xr = res.x[k].copy(), np.array([res.xr[k][0], res.xr[k][1], 0.5])
    out = (np.zeros((CHUNK, 12)), np.zeros((CHUNK, 3)), np.zeros((CHUNK, NPOWER)), np.zeros((CHUNK, loop.nrow)))
    loop.U[:] = 12.0
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        loop.run(x, xr, np.zeros(NPOWER), sim.p, win.grid, win.pieces, np.ones(2), problem.simulation.dt, *out)
        steps += CHUNK
    return steps / (time.perf_counter() - t0)


def ceiling(path: Path, runs: int, workers: int, steps_per_run: int, seed: int, tmp: Path,
            plots: bool, repeats: int) -> dict:
    """The compiled loop's rate in 1 and in ``workers`` processes at once, the fixed cost of
    the command, and the ceiling they give (see the module's text)."""
    def rates(n: int) -> list[float]:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--loop-child", str(path)]
        procs = [subprocess.Popen(cmd, env=_env(), stdout=subprocess.PIPE, text=True) for _ in range(n)]
        return [float(p.communicate()[0].strip().splitlines()[-1]) for p in procs]

    alone = max(rates(1)[0] for _ in range(2))
    together = max(sum(rates(workers)) for _ in range(2))
    fixed = min(command(str(path), workers, workers, seed, tmp / f"fixed-{k}", plots)[0] for k in range(repeats))
    total = runs * steps_per_run
    return {"loop_alone_steps_per_s": alone, "loop_together_steps_per_s": together, "fixed_s": fixed,
            "ceiling_steps_per_s": total / (fixed + total / together)}


def per_run_profile(problem, path: Path, seeds: list[int]) -> dict[str, float]:
    """Median CPU time [s] of each stage of a run in a worker (this process), the stages of
    :func:`gaussopt.simulation.realisation.run_realisation` called one by one (the run in one
    block, as a 5 s run is)."""
    pf = ensemble.ProblemFile.read(path)
    t_band = ensemble.band_times(problem.simulation.duration, problem.simulation.dt)
    stages: dict[str, list[float]] = {"set-up": [], "stepping": [], "row reactions": [], "reduction": []}
    realisation.run_realisation(realisation.RunJob(pf, 0, seeds[0], t_band))  # warm
    for k, seed in enumerate(seeds):
        c0 = time.process_time()
        sim, change = realisation.make_realisation(problem, seed)
        c1 = time.process_time()
        res = run_realisation_rows(problem, sim, change, "bench", realisation.BLOCK_ROWS)[0]
        c2 = time.process_time()
        reducer = realisation.RunReducer(realisation.RunJob(pf, k, seed, t_band), problem, sim)
        reactions = ensemble_columns(sim, res, getattr(reducer, "columns", realisation.ENSEMBLE_COLUMNS))
        c3 = time.process_time()
        reducer.add(res, reactions)
        c4 = time.process_time()
        for name, a, b in (("set-up", c0, c1), ("stepping", c1, c2), ("row reactions", c2, c3), ("reduction", c3, c4)):
            stages[name].append(b - a)
    out = {k: float(np.median(v)) for k, v in stages.items()}
    out["whole run"] = sum(out.values())
    return out


def _summary(rows: list[dict], workers: tuple[int, ...], runs: int, steps_per_run: int) -> list[dict]:
    table = []
    for w in workers:
        mine = [r for r in rows if r["workers"] == w]
        best = min(r["wall_time_s"] for r in mine)
        median = statistics.median(r["wall_time_s"] for r in mine)
        table.append({
            "workers": w, "runs": runs, "wall_best_s": best, "wall_median_s": median,
            "steps_per_s": runs * steps_per_run / best, "steps_per_s_median": runs * steps_per_run / median,
            "cpu_best_s": min(r["cpu_s"] for r in mine), "cpu_median_s": statistics.median(r["cpu_s"] for r in mine),
            "run_cpu_median_s": statistics.median(r["run_cpu_median_s"] for r in mine),
            "failed": max(r["failed"] for r in mine), "shared_start": mine[-1]["shared_start"],
        })
    return table


def _timed(path, runs: int, w: int, seed: int, out: Path, plots: bool, rep: int, src: str | None = None) -> dict:
    wall, cpu = command(str(path), runs, w, seed, out, plots, src)
    info = json.loads((out / "ensemble.json").read_text())
    return {"workers": w, "repeat": rep, "wall_time_s": wall, "cpu_s": cpu, "ensemble_wall_s": info["wall_time_s"],
            "run_cpu_median_s": info["run_cpu_time_s"]["p50"], "failed": info["failed"],
            "shared_start": info.get("shared_start")}


def bench(problem_name: str = "rough_road", runs: int = 1000, workers: tuple[int, ...] = (1, 2), seed: int = 0,
          repeats: int = 2, profile_runs: int = 40, plots: bool = True, baseline: str | None = None) -> dict:
    path = resolve_problem(problem_name)
    problem = load_problem(path)
    steps_per_run = int(round(problem.simulation.duration / problem.simulation.dt))
    seeds = [ensemble.realisation_seed(seed, k) for k in range(profile_runs)]
    ensemble.run_ensemble(path, 2, seed=seed, workers=1)  # warm the compile cache
    rows, base_rows, csvs = [], [], {}
    with tempfile.TemporaryDirectory(prefix="bench-ensemble-") as tmp:
        if baseline is not None:  # warm the baseline's compile cache
            command(str(path), 2, 1, seed, Path(tmp) / "warm", False, baseline)
        for rep in range(repeats):  # interleaved, so that a busy spell of the machine hits all counts
            for w in workers:
                out = Path(tmp) / f"w{w}-{rep}"
                rows.append(_timed(path, runs, w, seed, out, plots, rep))
                csvs.setdefault(w, (out / "ensemble.csv").read_bytes())
                if baseline is not None:
                    base_rows.append(_timed(path, runs, w, seed, Path(tmp) / f"b{w}-{rep}", plots, rep, baseline))
        top = ceiling(path, runs, max(workers), steps_per_run, seed, Path(tmp), plots, repeats)
    floor_rate, floor_cpu = stepping_floor(problem, seeds)
    profile = per_run_profile(problem, path, seeds)
    table = _summary(rows, workers, runs, steps_per_run)
    base_table = _summary(base_rows, workers, runs, steps_per_run) if baseline is not None else []
    for row, base in zip(table, base_table):
        row["x_baseline"] = row["steps_per_s"] / base["steps_per_s"]
        row["x_baseline_median"] = row["steps_per_s_median"] / base["steps_per_s_median"]
        row["x_baseline_cpu"] = base["cpu_median_s"] / row["cpu_median_s"]
    for row in table:
        row["speedup"] = row["steps_per_s"] / table[0]["steps_per_s"]
        row["of_floor"] = row["steps_per_s"] / (floor_rate * row["workers"])
    same = len({csvs[w] for w in workers}) == 1
    return {
        "problem": problem_name, "runs": runs, "seed": seed, "steps_per_run": steps_per_run, "cpus": _cpus(),
        "python": platform.python_version(), "machine": platform.platform(), "repeats": repeats,
        "plots": plots, "rows": table, "samples": rows, "baseline": baseline, "baseline_rows": base_table,
        "baseline_samples": base_rows, "stepping_floor_steps_per_s": floor_rate,
        "stepping_floor_cpu_per_run_s": floor_cpu, "per_run_cpu_s": profile, "same_numbers": same,
        "ceiling": top,
        "load_average": os.getloadavg(),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000, help="runs per ensemble (default: 1000)")
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts (default: 1,2)")
    ap.add_argument("--problem", default="rough_road", help="problem file or shipped name (default: rough_road)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=2, help="timings per worker count (default: 2)")
    ap.add_argument("--profile-runs", type=int, default=40, help="runs of the per-run profile (default: 40)")
    ap.add_argument("--no-plots", action="store_true", help="time the command with --no-plots")
    ap.add_argument("--baseline", default=None, metavar="SRC",
                    help="also time the command of this source tree (a checkout's src), in turn with this one")
    ap.add_argument("--quick", action="store_true", help="10 runs, one repeat: a smoke test of the script")
    ap.add_argument("--json", default=None, help="also write the numbers to this JSON file")
    ap.add_argument("--quiet", action="store_true", help="(kept for compatibility; the script prints tables only)")
    ap.add_argument("--loop-child", default=None, metavar="PROBLEM", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.loop_child:  # one process of the ceiling's measurement: print its loop rate
        print(loop_rate(args.loop_child, 1.5))
        return 0
    runs = 10 if args.quick else args.runs
    repeats = 1 if args.quick else args.repeats
    profile_runs = 5 if args.quick else args.profile_runs
    workers = tuple(int(w) for w in args.workers.split(","))
    data = bench(args.problem, runs, workers, args.seed, repeats, profile_runs, plots=not args.no_plots,
                 baseline=args.baseline)
    spr = data["steps_per_run"]
    print(f"## Ensembles: {data['problem']}, {runs} runs of {spr} steps, seed {data['seed']}, "
          f"{data['cpus']} CPUs free, best of {repeats}")
    print()
    print("| workers | whole command [s] (best / median) | steps/s | speed-up | x stepping floor x workers "
          "| median run, CPU [ms] | failed |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in data["rows"]:
        print(f"| {r['workers']} | {r['wall_best_s']:.2f} / {r['wall_median_s']:.2f} | {r['steps_per_s']:,.0f} | "
              f"{r['speedup']:.2f} | {r['of_floor']:.2f} | {1e3 * r['run_cpu_median_s']:.1f} | {r['failed']} |")
    print()
    print("| code | workers | whole command [s] (best / median) | steps/s (best / median) | CPU [s] (best / median) "
          "| shared start (reused / fallback) | x baseline (best / median / CPU) |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for code, table in (("this", data["rows"]), ("baseline", data["baseline_rows"])):
        for r in table:
            shared = r["shared_start"] or {}
            ratio = (f"{r['x_baseline']:.2f} / {r['x_baseline_median']:.2f} / {r['x_baseline_cpu']:.2f}"
                     if "x_baseline" in r else "")
            print(f"| {code} | {r['workers']} | {r['wall_best_s']:.2f} / {r['wall_median_s']:.2f} | "
                  f"{r['steps_per_s']:,.0f} / {r['steps_per_s_median']:,.0f} | {r['cpu_best_s']:.2f} / "
                  f"{r['cpu_median_s']:.2f} | {shared.get('reused', '-')} / {shared.get('fallback', '-')} | {ratio} |")
    print()
    print(f"stepping floor (Simulator.run alone, one process): {data['stepping_floor_steps_per_s']:,.0f} steps/s, "
          f"{1e3 * data['stepping_floor_cpu_per_run_s']:.2f} ms CPU per run")
    top = data["ceiling"]
    w = max(workers)
    print(f"ceiling: the compiled road loop alone {top['loop_alone_steps_per_s']:,.0f} steps/s in one process, "
          f"{top['loop_together_steps_per_s']:,.0f} summed in {w} processes at once; the command's fixed cost "
          f"(--runs {w}) {top['fixed_s']:.2f} s; so {runs} runs with {w} workers cannot beat "
          f"{top['ceiling_steps_per_s']:,.0f} steps/s here, whatever the code around the step")
    print()
    print("| a run in a worker | CPU [ms] | share |")
    print("| --- | ---: | ---: |")
    prof = data["per_run_cpu_s"]
    for k in ("set-up", "stepping", "row reactions", "reduction"):
        print(f"| {k} | {1e3 * prof[k]:.2f} | {prof[k] / prof['whole run']:.0%} |")
    print(f"| sum | {1e3 * prof['whole run']:.2f} | 100% |")
    print()
    print(f"load average at the end: {', '.join(f'{x:.2f}' for x in os.getloadavg())} "
          "(other processes on the machine stretch the wall times; the CPU times less so)")
    print(f"same numbers with every worker count: {'yes' if data['same_numbers'] else 'NO'}")
    if args.json:
        Path(args.json).write_text(json.dumps(data, indent=2) + "\n")
    return 0 if data["same_numbers"] else 1


if __name__ == "__main__":
    sys.exit(main())
