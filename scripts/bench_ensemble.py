#!/usr/bin/env python
"""Ensemble throughput (issue 5): runs per second of ``gaussopt simulate --runs`` on the
shipped rough_road problem (5 s at dt = 1 ms, a random bumpy road per run), with 1 worker and
with 2 (or ``--workers``), and the speed-up.

The clock covers the whole :func:`gaussopt.simulation.ensemble.run_ensemble` call as a user sees it:
starting the worker processes, each worker's one-time set-up (loading the model and the
compiled step from the disk cache, building its reaction maps), the runs, and collecting
the results; not the writing of the output files. With 1 worker the runs go in this
process; the compile cache is warmed before the clock starts. The same seed is used for
every worker count, and the script checks that the numbers agree.

Run from the repository root::

    OMP_NUM_THREADS=1 PYTHONPATH=src python scripts/bench_ensemble.py              # 1000 runs
    OMP_NUM_THREADS=1 PYTHONPATH=src python scripts/bench_ensemble.py --runs 100
    ... --workers 1,2,4 --json bench_ensemble.json

The speed-up is bounded by the number of free CPUs (``os.sched_getaffinity``); it is
printed beside the result.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
try:
    import gaussopt  # noqa: F401
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(HERE.parent / "src"))

import numpy as np

from gaussopt.simulation import ensemble
from gaussopt.problem import resolve_problem


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def bench(problem: str = "rough_road", runs: int = 1000, workers: tuple[int, ...] = (1, 2),
          seed: int = 0, progress: bool = True) -> dict:
    """Time ``runs`` realisations for each worker count; return a dict of rows
    (workers, wall_time_s, runs_per_s, speedup against the first count) and whether every
    count gave the same numbers."""
    path = resolve_problem(problem)
    ensemble.run_ensemble(path, 1, seed=seed, workers=1)  # warm the compile cache
    rows, reference, same = [], None, True
    for w in workers:
        bar = ensemble.TextProgress() if progress else None
        t0 = time.perf_counter()
        res = ensemble.run_ensemble(path, runs, seed=seed, workers=w, progress=bar)
        wall = time.perf_counter() - t0
        numbers = res.band_columns(), [(r.peaks, r.final, r.status) for r in res.runs]
        if reference is None:
            reference = numbers
        else:
            same &= all(np.array_equal(reference[0][k], numbers[0][k], equal_nan=True) for k in reference[0])
            same &= repr(reference[1]) == repr(numbers[1])
        rows.append({
            "workers": res.workers, "runs": runs, "failed": len(res.runs) - len(res.succeeded),
            "wall_time_s": wall, "runs_per_s": runs / wall,
            "run_wall_median_s": float(np.median([r.wall_time_s for r in res.runs])),
            "run_cpu_median_s": float(np.median([r.cpu_time_s for r in res.runs])),
        })
    for row in rows:
        row["speedup"] = row["runs_per_s"] / rows[0]["runs_per_s"]
    return {
        "problem": problem, "runs": runs, "seed": seed, "cpus": _cpus(),
        "python": platform.python_version(), "machine": platform.platform(),
        "rows": rows, "same_numbers": bool(same),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000, help="runs per worker count (default: 1000)")
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts (default: 1,2)")
    ap.add_argument("--problem", default="rough_road", help="problem file or shipped name (default: rough_road)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="10 runs: a smoke test of the script")
    ap.add_argument("--json", default=None, help="also write the numbers to this JSON file")
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    args = ap.parse_args(argv)
    runs = 10 if args.quick else args.runs
    workers = tuple(int(w) for w in args.workers.split(","))
    data = bench(args.problem, runs, workers, args.seed, progress=not args.quiet)
    print(f"## Ensembles: {data['problem']}, {runs} runs, seed {data['seed']}, {data['cpus']} CPUs free")
    print()
    print("| workers | wall time [s] | runs/s | speed-up | median run, wall [s] | median run, CPU [s] | failed |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in data["rows"]:
        print(f"| {r['workers']} | {r['wall_time_s']:.2f} | {r['runs_per_s']:.3g} | {r['speedup']:.2f} | "
              f"{r['run_wall_median_s']:.3f} | {r['run_cpu_median_s']:.3f} | {r['failed']} |")
    print()
    print(f"load average at the end: {', '.join(f'{x:.2f}' for x in os.getloadavg())} "
          "(other processes on the machine stretch the wall times; the CPU times are not)")
    print(f"same numbers with every worker count: {'yes' if data['same_numbers'] else 'NO'}")
    if args.json:
        Path(args.json).write_text(json.dumps(data, indent=2) + "\n")
    return 0 if data["same_numbers"] else 1


if __name__ == "__main__":
    sys.exit(main())
