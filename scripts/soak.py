"""Long-run soak test: a 600 s simulation streamed to disk.

Prints the constraint drift, the energy balance and the peak memory (RSS) of the process
for runs of increasing length, so that a flat memory profile can be seen side by side with
a baseline measured in the same run.

    python scripts/soak.py                 # 60 s and 600 s
    python scripts/soak.py --durations 10 60 600 --problem seed_turn
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CHILD = r"""
import json, resource, sys, time
from pathlib import Path
from gaussopt.problem import load_problem, resolve_problem, VoltageSchedule
from gaussopt.runner import run_problem
import dataclasses
problem = load_problem(resolve_problem(sys.argv[1]))
duration = float(sys.argv[2])
# a schedule that keeps switching: (12, 12), (12, 6), (6, 12), (-12, -12) every 5 s
times = [5.0 * k for k in range(int(duration // 5.0) + 1)]
pattern = [(12.0, 12.0), (12.0, 6.0), (6.0, 12.0), (-12.0, -12.0)]
U1 = [pattern[k % 4][0] for k in range(len(times))]
U2 = [pattern[k % 4][1] for k in range(len(times))]
problem = dataclasses.replace(
    problem, voltages=VoltageSchedule(tuple(times), tuple(U1), tuple(U2)),
    simulation=dataclasses.replace(problem.simulation, duration=duration),
)
t0 = time.perf_counter()
out = run_problem(problem, Path(sys.argv[3]), plots=False)
wall = time.perf_counter() - t0
eb = out.summary["energy_balance"]
print(json.dumps({
    "duration": duration, "steps": out.result.steps, "wall_s": wall,
    "status": out.result.status,
    "drift": out.summary["max_constraint_residual"],
    "energy_rel": eb.get("relative_residual"),
    "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
}))
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[60.0, 600.0])
    ap.add_argument("--problem", default="seed_turn")
    args = ap.parse_args(argv)
    import json

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, d in enumerate(args.durations):
            proc = subprocess.run(
                [sys.executable, "-c", CHILD, args.problem, str(d), str(Path(tmp) / f"r{k}")],
                capture_output=True, text=True, check=True,
            )
            rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    base = rows[0]
    print(f"# soak: {args.problem}, streamed to disk, a new process per run")
    print(f"{'duration [s]':>12} {'steps':>8} {'wall [s]':>9} {'status':>10} {'max|A qd|':>10} "
          f"{'energy rel':>10} {'peak RSS [MB]':>13} {'RSS / first':>11}")
    for r in rows:
        print(f"{r['duration']:12.0f} {r['steps']:8d} {r['wall_s']:9.2f} {r['status']:>10} {r['drift']:10.2e} "
              f"{r['energy_rel']:10.2e} {r['peak_rss_mb']:13.1f} {r['peak_rss_mb'] / base['peak_rss_mb']:11.2f}")
    ok = all(r["drift"] <= 1e-9 and r["energy_rel"] <= 1e-6 and r["status"] == "completed" for r in rows)
    print("bars (drift <= 1e-9, energy <= 1e-6):", "met" if ok else "NOT met")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
