"""Long-run soak test: ``gaussopt simulate`` of long runs streamed to disk, end to end.

Each run is a new process running the command (``--no-plots``), with a schedule that keeps
switching, (12, 12), (12, 6), (6, 12), (-12, -12) V every 5 s, for each duration and each
output setting: CSV with every row, CSV with ``--every 10`` and Parquet. Printed per run:
the end-to-end rate (steps over the whole process's wall time), the output size, the
constraint drift and the energy balance (from every step, whatever the decimation), and the
peak memory (RSS) of the process, with its ratio to the first run's, so that a flat memory
profile can be seen against a baseline measured in the same run.

    python scripts/soak.py                         # 60 s and 600 s
    python scripts/soak.py --durations 10 60 600 --problem seed_turn
    python scripts/soak.py --durations 2 --outputs csv   # a smoke test
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

HERE = Path(__file__).resolve().parent

OUTPUTS = {
    "csv": [],
    "csv-every10": ["--every", "10"],
    "parquet": ["--format", "parquet"],
}
"""Output settings: label -> extra arguments of ``gaussopt simulate``."""

CHILD = r"""
import json, resource, sys, time
t0 = time.perf_counter()
from gaussopt.cli import main
code = main(sys.argv[1:])
print(json.dumps({"code": code, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}))
"""


def soak_problem(name: str, duration: float) -> dict:
    """The problem ``name`` with the switching schedule, for ``duration`` seconds."""
    sys.path.insert(0, str(HERE.parent / "src"))
    from gaussopt.problem import resolve_problem

    tree = yaml.safe_load(Path(resolve_problem(name)).read_text(encoding="utf-8"))
    pattern = [(12.0, 12.0), (12.0, 6.0), (6.0, 12.0), (-12.0, -12.0)]
    knots = [{"t": 5.0 * k, "U1": pattern[k % 4][0], "U2": pattern[k % 4][1]}
             for k in range(int(duration // 5.0) + 1) if 5.0 * k < duration]
    tree["name"] = f"soak_{duration:g}s"
    tree["voltages"] = knots
    tree["simulation"] = {"duration": duration, "dt": tree.get("simulation", {}).get("dt", 0.001)}
    return tree


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[60.0, 600.0])
    ap.add_argument("--problem", default="seed_turn")
    ap.add_argument("--outputs", nargs="+", default=list(OUTPUTS), choices=list(OUTPUTS))
    ap.add_argument("--json", metavar="OUT", help="write the rows to this JSON file")
    args = ap.parse_args(argv)

    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE.parent / "src"), *filter(None, [env.get("PYTHONPATH")])])
    env.setdefault("OMP_NUM_THREADS", "1")
    rows = []
    with tempfile.TemporaryDirectory(prefix="gaussopt-soak-") as tmp:
        tmp = Path(tmp)
        for k, duration in enumerate(args.durations):
            problem = tmp / f"soak{k}.yaml"
            problem.write_text(yaml.safe_dump(soak_problem(args.problem, duration)), encoding="utf-8")
            for label in args.outputs:
                out = tmp / f"r{k}-{label}"
                cmd = [sys.executable, "-c", CHILD, "simulate", str(problem), "--out", str(out),
                       "--no-plots", "--quiet", *OUTPUTS[label]]
                t0 = time.perf_counter()
                proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=7200)
                wall = time.perf_counter() - t0
                if proc.returncode != 0:
                    raise SystemExit(f"soak: {' '.join(cmd[3:])} failed ({proc.returncode}): {proc.stderr.strip()[-400:]}")
                child = json.loads(proc.stdout.strip().splitlines()[-1])
                summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
                size = sum(p.stat().st_size for p in out.iterdir() if p.is_file())
                rows.append({
                    "duration": duration, "output": label, "steps": summary["steps"], "rows": summary["rows"],
                    "wall_s": wall, "steps_per_s": summary["steps"] / wall, "bytes": size,
                    "status": summary["status"], "drift": summary["max_constraint_residual"],
                    "energy_rel": summary["energy_balance"].get("relative_residual"),
                    "peak_rss_mb": child["peak_rss_mb"], "timings_s": summary.get("timings_s"),
                })
                for p in out.iterdir():  # keep the disk free for the next run
                    p.unlink()
    base = rows[0]
    print(f"# soak: {args.problem}, `gaussopt simulate --no-plots` as a whole process per run")
    print(f"{'duration [s]':>12} {'output':>12} {'steps':>8} {'rows':>8} {'wall [s]':>9} {'steps/s':>9} "
          f"{'size [MB]':>9} {'status':>10} {'max|A qd|':>10} {'energy rel':>10} {'RSS [MB]':>9} {'RSS / first':>11}")
    for r in rows:
        print(f"{r['duration']:12.0f} {r['output']:>12} {r['steps']:8d} {r['rows']:8d} {r['wall_s']:9.2f} "
              f"{r['steps_per_s']:9,.0f} {r['bytes'] / 1e6:9.1f} {r['status']:>10} {r['drift']:10.2e} "
              f"{r['energy_rel']:10.2e} {r['peak_rss_mb']:9.1f} {r['peak_rss_mb'] / base['peak_rss_mb']:11.2f}")
    ok = all(r["drift"] <= 1e-9 and r["energy_rel"] <= 1e-6 and r["status"] == "completed" for r in rows)
    print("bars (drift <= 1e-9, energy <= 1e-6):", "met" if ok else "NOT met")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
