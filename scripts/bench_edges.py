#!/usr/bin/env python
"""The edges at scale (issue 14): how long a report takes and how much memory it needs as
the run grows, and how soon Ctrl-C stops an optimisation as the NLP grows.

``report``: slip_turn (3.5 s at dt = 1 ms, wheel slip: the longest tables of the shipped
runs) at 1x, 10x and 100x its duration. Each run is simulated into a folder by the command
line (``simulate --no-plots``: the baseline, measured in the same run), then reported; each
command runs in its own process, which reports its wall time and its peak resident memory.
The ratio is the report's time over the simulation's.

``interrupt``: ``gaussopt optimize figure_eight --intervals N`` for growing N, in a child
process with ``--verbose``; once it has printed IPOPT's iteration 1, SIGINT is sent and
the time until the process has exited (the iterate written, exit code 130) is measured.
The baseline is the length of one IPOPT iteration of the same process (the time between
its iterations 0 and 1 as it printed them): the stop comes at the next iteration, so the
ratio should stay near 1 to 2 whatever N.

Run from the repository root::

    OMP_NUM_THREADS=1 PYTHONPATH=src python scripts/bench_edges.py
    ... --sections report --scales 1,10,100 --repeats 3
    ... --sections interrupt --intervals 100,400,1600
    ... --quick          # tiny sizes, to check that the script runs

The machine is shared: read the ratios, and take the minima over ``--repeats``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SRC = HERE.parent / "src"

CHILD = """
import json, resource, sys, time
t0 = time.perf_counter()
from gaussopt.cli import main
code = main(sys.argv[1:])
print(json.dumps({"code": code, "wall_s": time.perf_counter() - t0,
                  "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}))
"""
"""A command line run in a fresh process that prints its exit code, its wall time (imports
included) and its peak resident memory [MB] as the last line."""


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), *filter(None, [env.get("PYTHONPATH")])])
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("MPLBACKEND", "Agg")
    return env


def _measure(argv: list[str]) -> dict:
    proc = subprocess.run([sys.executable, "-c", CHILD, *argv], env=_env(), capture_output=True, text=True,
                          timeout=3600)
    if proc.returncode != 0:
        raise RuntimeError(proc.stdout[-2000:] + proc.stderr[-2000:])
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    if out["code"] != 0:
        raise RuntimeError(f"{argv}: exit {out['code']}: {proc.stderr[-2000:]}")
    return out


def bench_report(scales: list[int], repeats: int, base: str = "slip_turn") -> list[dict]:
    import yaml

    sys.path.insert(0, str(SRC))
    from gaussopt.problem import resolve_problem

    tree = yaml.safe_load(resolve_problem(base).read_text(encoding="utf-8"))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for scale in scales:
            t = dict(tree)
            t["simulation"] = {**tree["simulation"], "duration": tree["simulation"]["duration"] * scale}
            prob = Path(tmp) / f"{base}_{scale}x.yaml"
            prob.write_text(yaml.safe_dump(t), encoding="utf-8")
            out = Path(tmp) / f"run_{scale}x"
            sims, reps = [], []
            for _ in range(repeats):
                sims.append(_measure(["simulate", str(prob), "--out", str(out), "--no-plots", "--quiet"]))
                reps.append(_measure(["report", str(out), "--quiet"]))
            size = sum(f.stat().st_size for f in out.glob("*.csv")) / 1e6
            sim_s = min(m["wall_s"] for m in sims)
            rep_s = min(m["wall_s"] for m in reps)
            rows.append({
                "scale": scale, "duration_s": t["simulation"]["duration"],
                "rows": json.loads((out / "summary.json").read_text())["rows"], "csv_mb": size,
                "simulate_s": sim_s, "report_s": rep_s, "ratio": rep_s / sim_s,
                "simulate_rss_mb": max(m["max_rss_mb"] for m in sims),
                "report_rss_mb": max(m["max_rss_mb"] for m in reps),
            })
            r = rows[-1]
            print(f"| {scale}x | {r['duration_s']:g} | {r['rows']:,} | {r['csv_mb']:.0f} | {sim_s:.2f} | "
                  f"{rep_s:.2f} | {r['ratio']:.2f} | {r['simulate_rss_mb']:.0f} | {r['report_rss_mb']:.0f} |",
                  flush=True)
    return rows


def _interrupt_once(intervals: int) -> dict:
    cmd = [sys.executable, "-m", "gaussopt", "optimize", "figure_eight", "--intervals", str(intervals),
           "--verbose", "--no-plots"]
    with tempfile.TemporaryDirectory() as tmp:
        proc = subprocess.Popen([*cmd, "--out", str(Path(tmp) / "o")], env=_env(), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, bufsize=1)
        times = {}
        try:
            while True:
                line = proc.stderr.readline()
                if not line:
                    raise RuntimeError(f"N = {intervals}: ended before IPOPT's iteration 1")
                m = re.match(r"\s*iter\s+(\d+)\s.*\s([\d.]+) s$", line.rstrip())
                if m:
                    times[int(m.group(1))] = float(m.group(2))
                    if 1 in times:
                        break
            t_sig = time.perf_counter()
            proc.send_signal(signal.SIGINT)
            proc.stderr.read()
            proc.stdout.read()
            code = proc.wait()
            t_exit = time.perf_counter()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        info = json.loads((Path(tmp) / "o" / "summary.json").read_text())
    if code != 130:
        raise RuntimeError(f"N = {intervals}: exit {code}, expected 130")
    iteration = times[1] - times[0]
    return {"intervals": intervals, "iteration_s": iteration, "stop_s": t_exit - t_sig,
            "ratio": (t_exit - t_sig) / iteration, "iterations": info["iterations"]}


def bench_interrupt(intervals: list[int], repeats: int) -> list[dict]:
    rows = []
    for n in intervals:
        runs = [_interrupt_once(n) for _ in range(repeats)]
        best = min(runs, key=lambda r: r["stop_s"])
        rows.append(best)
        print(f"| {n} | {best['iteration_s']:.3f} | {best['stop_s']:.2f} | {best['ratio']:.2f} | "
              f"{best['iterations']} |", flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", default="report,interrupt", help="report, interrupt (comma separated)")
    ap.add_argument("--scales", default="1,10,100", help="report: multiples of slip_turn's 3.5 s")
    ap.add_argument("--intervals", default="100,400,1600", help="interrupt: collocation intervals N")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each size (the minimum is shown)")
    ap.add_argument("--quick", action="store_true", help="tiny sizes, one repeat: check that it runs")
    ap.add_argument("--json", default=None, help="also write the rows to this JSON file")
    args = ap.parse_args(argv)
    sections = [s.strip() for s in args.sections.split(",") if s.strip()]
    scales = [1, 2] if args.quick else [int(s) for s in args.scales.split(",")]
    intervals = [100] if args.quick else [int(s) for s in args.intervals.split(",")]
    repeats = 1 if args.quick else max(args.repeats, 1)
    out: dict = {}
    if "report" in sections:
        print("## Report against the simulation of the same run\n")
        print("| size | duration [s] | rows | CSV [MB] | simulate [s] | report [s] | report / simulate "
              "| simulate peak RSS [MB] | report peak RSS [MB] |")
        print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
        out["report"] = bench_report(scales, repeats)
        print()
    if "interrupt" in sections:
        print("## Ctrl-C during IPOPT: time to exit against one iteration\n")
        print("| N | one iteration [s] | signal to exit [s] | ratio | iterations done |")
        print("| --- | --- | --- | --- | --- |")
        out["interrupt"] = bench_interrupt(intervals, repeats)
        print()
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
