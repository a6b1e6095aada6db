"""What a user gets: ``gaussopt simulate`` of a long run as a whole process, against MuJoCo.

Both sides are timed as whole processes (interpreter start, imports, model, stepping and the
output files), alternating, several repeats; the best and the median of the repeats are
printed with the ratios, all measured in the same run:

- MuJoCo: a fresh Python that imports mujoco, loads the robot's MJCF (``scripts/mjcf.py``,
  the fair model: sphere wheels, frictionless caster, MuJoCo's ``dcmotor``), settles it,
  runs ``mujoco.rollout`` (Euler, one thread: the fastest MuJoCo variant here) for the same
  steps under the same voltages, and writes a CSV of 8 columns (t, x, y, psi, V, Omega, i1,
  i2) at full precision with ``np.savetxt`` (``%.17g``);
- gaussopt: ``python -m gaussopt simulate PROBLEM --out DIR --quiet`` with CSV tables
  (16 + 46 columns), with Parquet tables, and with CSV and the figures.

The problem is the seed robot with the seed's voltage knots repeated every 5 s, rolling
friction off (MuJoCo's fair model has none), dt = 1 ms. Every command runs once untimed
first (imports, the compile cache: the environment's, or a fresh folder with
``--fresh-cache``; Python's bytecode cache, in a folder of the run's own, as an installed
package has it).

    python scripts/bench_simulate.py                    # 60 s runs, 5 repeats
    python scripts/bench_simulate.py --duration 60 --repeats 7 --json out.json
    python scripts/bench_simulate.py --quick            # a smoke test: 1 s, 1 repeat
    python scripts/bench_simulate.py --duration 600 --every 10 --cases parquet --baseline-src ../other/src

``--every K`` keeps every K-th row on both sides (gaussopt's ``--every K``; MuJoCo's
``np.savetxt`` of every K-th row), ``--cases`` picks the gaussopt commands, and
``--baseline-src`` times the same commands with another checkout's package, interleaved.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import mjcf  # noqa: E402  (scripts/mjcf.py)

from gaussopt.problem import load_problem, resolve_problem  # noqa: E402

FLOOR = "gaussopt simulate of 1 step (start-up floor)"
PERIOD = 5.0
"""The seed's knots (12/12 V at 0 s, 12/6 V at 2 s) repeat with this period [s]."""

MUJOCO_CHILD = r"""
import sys
import numpy as np
import mujoco
from mujoco import rollout

xml, volts, out, mu_n, mu_b, settle, every = sys.argv[1:8]
model = mujoco.MjModel.from_xml_path(xml)
jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "platform")
d0 = model.jnt_dofadr[jid]
model.dof_damping[d0 : d0 + 3] = float(mu_n)
model.dof_damping[d0 + 3 : d0 + 5] = 0.0
model.dof_damping[d0 + 5] = float(mu_b)
data = mujoco.MjData(model)
mujoco.mj_forward(model, data)
for _ in range(int(settle)):
    mujoco.mj_step(model, data)
data.time = 0.0
spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
state = np.empty(mujoco.mj_stateSize(model, spec))
mujoco.mj_getState(model, data, state, spec)
U = np.load(volts)
states, _ = rollout.rollout(model, data, state[None], np.ascontiguousarray(U[None]))
st = states[0]
nq, nv = model.nq, model.nv
q, v, act = st[:, 1 : 1 + nq], st[:, 1 + nq : 1 + nq + nv], st[:, 1 + nq + nv : 1 + nq + nv + model.na]
w, x, y, z = q[:, 3], q[:, 4], q[:, 5], q[:, 6]
psi = np.unwrap(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
V = np.cos(psi) * v[:, 0] + np.sin(psi) * v[:, 1]
t = model.opt.timestep * np.arange(1, len(st) + 1)
table = np.column_stack([t, q[:, 0], q[:, 1], psi, V, v[:, 5], act[:, 0], act[:, 1]])
np.savetxt(out, table[:: int(every)], fmt="%.17g", delimiter=",", header="t,x,y,psi,V,Omega,i1,i2", comments="")
"""


def problem_tree(duration: float) -> dict:
    """The benchmark problem: seed_turn's robot without rolling friction, the seed's knots
    every PERIOD seconds, dt = 1 ms."""
    tree = yaml.safe_load(Path(resolve_problem("seed_turn")).read_text(encoding="utf-8"))
    tree["name"] = f"bench_{duration:g}s"
    tree["robot"]["rolling_friction"] = 0.0
    knots = []
    t0 = 0.0
    while t0 < duration - 1e-12:
        for t, u1, u2 in ((0.0, 12.0, 12.0), (2.0, 12.0, 6.0)):
            if t0 + t < duration - 1e-12:
                knots.append({"t": t0 + t, "U1": u1, "U2": u2})
        t0 += PERIOD
    tree["voltages"] = knots
    tree["simulation"] = {"duration": duration, "dt": 0.001}
    return tree


def voltage_grid(tree: dict, nsteps: int, dt: float) -> np.ndarray:
    """The voltages in force during each step (nsteps, 2), zero-order hold."""
    times = np.array([k["t"] for k in tree["voltages"]])
    U = np.array([[k["U1"], k["U2"]] for k in tree["voltages"]])
    t = dt * np.arange(nsteps)
    return U[np.clip(np.searchsorted(times, t + 1e-12, side="right") - 1, 0, None)]


def timed(cmd: list[str], env: dict, cwd: Path) -> tuple[float, float]:
    """Wall time [s] of a whole process and the CPU time [s] it used (user + system, all
    its threads); raises if it fails."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=900)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[:6])} ... exit {proc.returncode}: {proc.stderr.strip()[-500:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.iterdir() if p.is_file())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="simulated time [s] (default 60)")
    ap.add_argument("--repeats", type=int, default=5, help="timed repeats of each command (default 5)")
    ap.add_argument("--quick", action="store_true", help="a smoke test: 1 s runs, 1 repeat")
    ap.add_argument("--no-mujoco", action="store_true", help="skip MuJoCo even if installed")
    ap.add_argument("--fresh-cache", action="store_true", help="compile into a fresh cache folder (default: the environment's)")
    ap.add_argument("--baseline-src", metavar="DIR", default=None,
                    help="also time the CSV commands with the gaussopt package found in DIR (e.g. the "
                         "src folder of another checkout), side by side")
    ap.add_argument("--every", type=int, default=1, metavar="K", help="keep every K-th row on both sides (default 1)")
    ap.add_argument("--cases", default="csv,parquet,figures",
                    help="comma-separated gaussopt commands to time: csv, parquet, figures (default all)")
    ap.add_argument("--json", metavar="OUT", help="write the numbers to this JSON file")
    args = ap.parse_args(argv)
    if args.quick:
        args.duration, args.repeats = 1.0, 1
    dt = 0.001
    nsteps = int(round(args.duration / dt))
    tree = problem_tree(args.duration)
    robot = load_problem(resolve_problem("seed_turn")).robot
    use_mujoco = mjcf.available() and mjcf.has_dcmotor() and not args.no_mujoco

    results: dict = {"duration_s": args.duration, "steps": nsteps, "repeats": args.repeats, "rows": {}}
    with tempfile.TemporaryDirectory(prefix="gaussopt-bench-simulate-") as tmp:
        tmp = Path(tmp)
        env = dict(os.environ)
        if args.fresh_cache:
            env["GAUSSOPT_CACHE_DIR"] = str(tmp / "cache")
        # the package's bytecode cached as an installed package has it (pip compiles it),
        # even where the environment says not to write it (PYTHONDONTWRITEBYTECODE)
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = str(tmp / "pycache")
        env.setdefault("OMP_NUM_THREADS", "1")
        env.setdefault("MPLBACKEND", "Agg")
        src = str(HERE.parent / "src")
        env["PYTHONPATH"] = os.pathsep.join([src, *filter(None, [env.get("PYTHONPATH")])])
        problem = tmp / "bench.yaml"
        problem.write_text(yaml.safe_dump(tree, sort_keys=False), encoding="utf-8")
        floor = tmp / "floor.yaml"  # one step: what a process costs before it simulates
        floor.write_text(yaml.safe_dump({**tree, "simulation": {"duration": dt, "dt": dt}}, sort_keys=False),
                         encoding="utf-8")
        gauss = [sys.executable, "-m", "gaussopt", "simulate", str(problem), "--quiet"]
        if args.every > 1:
            gauss += ["--every", str(args.every)]
        chosen = {
            "csv": ("gaussopt simulate, CSV", ["--no-plots"]),
            "parquet": ("gaussopt simulate, Parquet", ["--no-plots", "--format", "parquet"]),
            "figures": ("gaussopt simulate, CSV and figures", []),
        }
        picked = [chosen[c.strip()] for c in args.cases.split(",") if c.strip()]
        cases = {label: gauss + extra + ["--out", str(tmp / label.split(", ")[1].replace(" ", "_"))]
                 for label, extra in picked}
        cases[FLOOR] = [sys.executable, "-m", "gaussopt", "simulate", str(floor), "--quiet", "--no-plots",
                        "--out", str(tmp / "floor")]
        envs = {label: env for label in cases}
        baselines = {}
        if args.baseline_src:
            base_env = dict(env)
            base_env["PYTHONPATH"] = os.pathsep.join([str(Path(args.baseline_src).resolve()),
                                                      *filter(None, [os.environ.get("PYTHONPATH")])])
            for label, extra in picked:
                ref = "baseline: " + label.split("gaussopt ")[1]
                cases[ref] = gauss + extra + ["--out", str(tmp / ("base_" + label.split(", ")[1].replace(" ", "_")))]
                envs[ref] = base_env
                baselines[label] = ref
        if use_mujoco:
            (tmp / "robot.xml").write_text(mjcf.robot_mjcf(robot, integrator="Euler", motor="dcmotor"), encoding="utf-8")
            np.save(tmp / "volts.npy", voltage_grid(tree, nsteps, dt))
            settle = int(round(0.5 / dt))
            cases = {"MuJoCo rollout + np.savetxt (8 columns)": [
                sys.executable, "-c", MUJOCO_CHILD, str(tmp / "robot.xml"), str(tmp / "volts.npy"),
                str(tmp / "mujoco.csv"), repr(robot.resistance_linear), repr(robot.resistance_angular), str(settle),
                str(args.every),
            ], **cases}
        for label, cmd in cases.items():  # warm-up: imports, the compile cache
            timed(cmd, envs.get(label, env), tmp)
        walls: dict[str, list[float]] = {label: [] for label in cases}
        cpus: dict[str, list[float]] = {label: [] for label in cases}
        for _ in range(args.repeats):  # round robin: a change of the machine's load hits all alike
            for label, cmd in cases.items():
                wall, cpu = timed(cmd, envs.get(label, env), tmp)
                walls[label].append(wall)
                cpus[label].append(cpu)
        sizes = {label: folder_bytes(Path(cmd[cmd.index("--out") + 1])) for label, cmd in cases.items()
                 if "--out" in cmd and label != FLOOR}
        if use_mujoco:
            sizes["MuJoCo rollout + np.savetxt (8 columns)"] = (tmp / "mujoco.csv").stat().st_size
        timings = {label: json.loads((Path(cmd[cmd.index("--out") + 1]) / "summary.json").read_text())["timings_s"]
                   for label, cmd in cases.items() if label.startswith("gaussopt simulate,")}

    base_label = next(iter(cases)) if use_mujoco else None
    best = {k: min(v) for k, v in walls.items()}
    med = {k: statistics.median(v) for k, v in walls.items()}
    cpu = {k: min(v) for k, v in cpus.items()}
    print(f"# gaussopt simulate as a whole process: {args.duration:g} s run, {nsteps:,} steps, every "
          f"{args.every} rows kept, best and median of {args.repeats}; CPU: user + system of all threads, best")
    head = (f"{'command':46s} {'best s':>7s} {'median s':>8s} {'steps/s':>10s} {'x MuJoCo':>9s} "
            f"{'CPU s':>6s} {'x MuJoCo':>9s} {'MB':>6s}")
    print(head)
    for label in cases:
        ratio = best[base_label] / best[label] if base_label else float("nan")
        cpu_ratio = cpu[base_label] / cpu[label] if base_label else float("nan")
        row = {"best_s": best[label], "median_s": med[label], "walls_s": walls[label], "cpu_s": cpu[label],
               "cpus_s": cpus[label]}
        results["rows"][label] = row
        if label == FLOOR:
            print(f"{label:46s} {best[label]:7.3f} {med[label]:8.3f} {'':>10s} {'':>9s} {cpu[label]:6.2f}")
            continue
        row.update({"steps_per_s": nsteps / best[label], "x_mujoco_best": ratio,
                    "x_mujoco_median": med[base_label] / med[label] if base_label else None,
                    "x_mujoco_cpu": cpu_ratio, "bytes": sizes.get(label)})
        print(f"{label:46s} {best[label]:7.3f} {med[label]:8.3f} {nsteps / best[label]:10,.0f} "
              f"{ratio:9.2f} {cpu[label]:6.2f} {cpu_ratio:9.2f} {sizes.get(label, 0) / 1e6:6.1f}")
    if not base_label:
        print("   MuJoCo: " + ("skipped (--no-mujoco)" if args.no_mujoco else "not installed, or without dcmotor (pip install .[bench])"))
    csv, pq, fig = ("gaussopt simulate, CSV", "gaussopt simulate, Parquet", "gaussopt simulate, CSV and figures")
    if csv in best and fig in best:
        plots_extra = best[fig] / best[csv] - 1.0
        plots_extra_med = med[fig] / med[csv] - 1.0
        results["plots_extra"] = {"best": plots_extra, "median": plots_extra_med}
        print(f"   figures add {100 * plots_extra:.0f} % to the CSV run (medians: {100 * plots_extra_med:.0f} %; "
              "target <= 30 %)")
    results["timings_s"] = timings
    if base_label:
        for label, target in ((csv, 1.8), (pq, 6.0 if args.every > 1 else 2.5)):
            if label not in results["rows"]:
                continue
            r = results["rows"][label]
            print(f"   {label}: {r['x_mujoco_best']:.2f}x MuJoCo's rate (medians: {r['x_mujoco_median']:.2f}x; target >= {target:g}x)")
        print(f"   the start-up floor alone is {best[base_label] / best[FLOOR]:.2f}x MuJoCo's whole process "
              f"(medians: {med[base_label] / med[FLOOR]:.2f}x): no run can be faster than that")
    if baselines:
        cpu_med = {k: statistics.median(v) for k, v in cpus.items()}
        for label, ref in baselines.items():
            print(f"   {label}: {best[ref] / best[label]:.2f}x faster than the baseline "
                  f"(medians: {med[ref] / med[label]:.2f}x; CPU best {cpu[ref] / cpu[label]:.2f}x, "
                  f"median {cpu_med[ref] / cpu_med[label]:.2f}x)")
        results["baseline_speedup"] = {
            label: {"best": best[ref] / best[label], "median": med[ref] / med[label], "cpu": cpu[ref] / cpu[label],
                    "cpu_median": cpu_med[ref] / cpu_med[label]}
            for label, ref in baselines.items()}
    print("   inside gaussopt (summary.json timings_s of the last run):")
    for name, t in timings.items():
        print(f"     {name.split(', ')[1]:18s} " + ", ".join(f"{k} {v:.3f} s" for k, v in t.items()))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
