#!/usr/bin/env python
"""What load spectra cost an ensemble: the whole command
``gaussopt simulate PROBLEM --runs N --workers W`` on a 1 km ISO 8608 class C road (the
shipped ``rough_road`` robot and schedule, 5 s runs at dt = 1 ms), without and with a
``spectra: {from: 0.5}`` section (the default reactions and exponents), measured side by
side.

The two problem files are made from ``problems/rough_road.yaml`` in a temporary folder.
The compile cache is warmed first (one run of each). Then the two commands run
interleaved (without, with, without, with, ...), ``--repeats`` each; for each the script
takes the CPU time of the whole process tree (user + system of the command, its workers
and its figure processes, from ``getrusage(RUSAGE_CHILDREN)``) and the wall time, and
prints the best and the median of each and their ratios, with against without. CPU time
is the steadier figure on a shared machine (other processes stretch wall times).

With ``--check`` it also runs the command with spectra once more with one worker and
checks that its tables are the same bytes as with ``W`` workers (the same seed).

Run from the repository root::

    OMP_NUM_THREADS=1 PYTHONPATH=src python scripts/bench_spectra.py              # 1000 runs, 5 repeats
    OMP_NUM_THREADS=1 PYTHONPATH=src python scripts/bench_spectra.py --runs 500 --repeats 7
    ... --workers 2 --json bench_spectra.json --check
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

ROAD = {"kind": "iso8608", "class": "C", "step": 0.01, "length": 1000.0}
"""The road of both problems (the suspension of ``rough_road``)."""
SPECTRA = {"from": 0.5}
"""The section of the problem with spectra: default reactions, exponents 3, 5, 10."""
TABLES = ("runs.csv", "ensemble.csv", "spectra.csv", "range_mean.csv")


def problems(folder: Path) -> dict[str, Path]:
    """``without`` and ``with``: the two problem files, written into ``folder``."""
    doc = yaml.safe_load((ROOT / "problems" / "rough_road.yaml").read_text(encoding="utf-8"))
    road = doc["disturbances"]["road"]
    doc["disturbances"]["road"] = {"suspension": road["suspension"], **ROAD}
    doc["name"] = "rough_road_iso_c"
    out = {}
    for case, extra in (("without", {}), ("with", {"spectra": SPECTRA})):
        path = folder / f"{case}.yaml"
        path.write_text(yaml.safe_dump({**doc, **extra}, sort_keys=False), encoding="utf-8")
        out[case] = path
    return out


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("MPLBACKEND", "Agg")
    return env


def command(problem: Path, runs: int, workers: int, seed: int, out: Path) -> tuple[float, float]:
    """(CPU, wall) [s] of one whole ``gaussopt simulate PROBLEM --runs ...`` process tree."""
    args = [sys.executable, "-m", "gaussopt", "simulate", str(problem), "--runs", str(runs),
            "--workers", str(workers), "--seed", str(seed), "--out", str(out), "--quiet"]
    if out.exists():
        shutil.rmtree(out)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(args, env=_env(), capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(args)}: exit {proc.returncode}\n{proc.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cpu, wall


def stats(values: list[float]) -> dict[str, float]:
    return {"best": min(values), "median": statistics.median(values)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    ap.add_argument("--check", action="store_true",
                    help="check that the tables with spectra are the same bytes with 1 worker")
    args = ap.parse_args(argv)
    folder = Path(tempfile.mkdtemp(prefix="bench-spectra-"))
    try:
        paths = problems(folder)
        for case in ("without", "with"):  # the compile cache, warm before any clock
            command(paths[case], 2, 1, args.seed, folder / f"warm-{case}")
        cpu: dict[str, list[float]] = {"without": [], "with": []}
        wall: dict[str, list[float]] = {"without": [], "with": []}
        for k in range(args.repeats):
            for case in ("without", "with"):
                c, w = command(paths[case], args.runs, args.workers, args.seed, folder / f"out-{case}")
                cpu[case].append(c)
                wall[case].append(w)
                print(f"  repeat {k + 1}: {case:7s} CPU {c:7.2f} s, wall {w:7.2f} s", flush=True)
        result = {"runs": args.runs, "workers": args.workers, "repeats": args.repeats, "road": ROAD,
                  "spectra": SPECTRA, "cpu_s": {c: stats(v) for c, v in cpu.items()},
                  "wall_s": {c: stats(v) for c, v in wall.items()}, "samples": {"cpu_s": cpu, "wall_s": wall}}
        for kind in ("cpu_s", "wall_s"):
            r = result[kind]
            result[f"ratio_{kind}"] = {s: r["with"][s] / r["without"][s] for s in ("best", "median")}
        print(f"\n## Load spectra in an ensemble: {args.runs} runs of 5 s, ISO 8608 class C, 1 km, "
              f"--workers {args.workers}, {args.repeats} interleaved repeats\n")
        print("| | CPU best [s] | CPU median [s] | wall best [s] | wall median [s] |")
        print("| --- | ---: | ---: | ---: | ---: |")
        for case in ("without", "with"):
            c, w = result["cpu_s"][case], result["wall_s"][case]
            print(f"| {case} spectra | {c['best']:.2f} | {c['median']:.2f} | {w['best']:.2f} | {w['median']:.2f} |")
        rc, rw = result["ratio_cpu_s"], result["ratio_wall_s"]
        print(f"| ratio | {rc['best']:.3f} | {rc['median']:.3f} | {rw['best']:.3f} | {rw['median']:.3f} |")
        if args.check:
            one = folder / "check-one"
            command(paths["with"], args.runs, 1, args.seed, one)
            same = all((one / n).read_bytes() == (folder / "out-with" / n).read_bytes()
                       for n in TABLES if n != "runs.csv")
            result["same_bytes_1_and_w_workers"] = same
            print(f"\nensemble.csv, spectra.csv, range_mean.csv the same bytes for 1 and {args.workers} workers: {same}")
            if not same:
                return 1
        if args.json is not None:
            args.json.write_text(json.dumps(result, indent=2), encoding="utf-8")
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
