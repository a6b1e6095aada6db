"""Benchmark of ``gaussopt identify`` (issue 16): accuracy on a realistic log, the
reactions' error, the cost against the log's length, and what the friction smoothing does.

Run from the repository root::

    python scripts/bench_identify.py                        # all sections (10 s, 60 s, 600 s logs)
    python scripts/bench_identify.py --sections accuracy --seeds 20
    python scripts/bench_identify.py --sections scaling --lengths 10,60,600
    python scripts/bench_identify.py --sections scaling --lengths 60,600 --memory-limit 4

Sections:

- ``accuracy``: the 12 s, 100 Hz log of ``identify_demo`` remade with ``--seeds`` noise
  seeds (1 mm on x, y, 2 mrad on psi, 0.03 A on i1, i2; the true robot is the seed's
  default): the error of each recovered parameter against its reported std (per seed, and
  the rms of error/std over the seeds, which is 1 when the stds are right), solve time and
  iterations, and the rms error of the estimated reactions (F_lat, F_trac1, F_trac2, |R12|,
  M12) against the simulator's own on the same rows, relative to their rms;
- ``scaling``: logs of ``--lengths`` seconds at 100 Hz (seeded steps of both voltages every
  0.3 to 0.8 s, the same noise), each fitted in a fresh process (so that its peak memory is
  its own): set-up, solve, iterations, time per iteration, peak RSS, and their ratios to
  the shortest log per second of log (1 means linear), with the log-log slopes;
  ``--memory-limit GB`` runs each under that address-space limit (``ulimit -v``);
- ``smoothing``: rolling friction delta among the unknowns on a log whose wheels stop and
  stick (both motors off for 1.5 s, three times) and on one where they keep rolling, for
  friction-sign widths eps = 0.1, 0.01, 0.001 rad/s: the bias of delta in stds, and the
  replay's deviation.

The machine is shared: read the ratios, measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
os.environ.setdefault("OMP_NUM_THREADS", "1")

from gaussopt.estimation import Identifier, MeasuredLog  # noqa: E402
from gaussopt.problem import default_robot, load_problem  # noqa: E402
from gaussopt.problem.robot import robot_value, robot_with  # noqa: E402
from gaussopt.problem.specs import InitialState, VoltageSchedule  # noqa: E402
from gaussopt.simulation.reactions import reaction_columns  # noqa: E402
from gaussopt.simulation.simulator import Simulator  # noqa: E402

NOISE = {"x": 1e-3, "y": 1e-3, "psi": 2e-3, "i1": 0.03, "i2": 0.03}
RATE = 100.0
SIM_DT = 5e-4
REACTIONS = ("F_lat", "F_trac1", "F_trac2", "R12", "M12")


def steps_schedule(duration: float, seed: int) -> VoltageSchedule:
    """Both voltages stepped every 0.3 ... 0.8 s (on the 10 ms rows), levels 5 ... 14 V
    +- 4 V of differential: a path of turns both ways at up to 1 m/s."""
    rng = np.random.default_rng(seed)
    t, times, u1, u2 = 0.0, [], [], []
    while t < duration - 1e-9:
        base, d = rng.uniform(5, 14), rng.uniform(-4, 4)
        times.append(round(t, 2))
        u1.append(round(base + d, 1))
        u2.append(round(base - d, 1))
        t += float(rng.choice([0.3, 0.4, 0.5, 0.6, 0.7, 0.8]))
    return VoltageSchedule(tuple(times), tuple(u1), tuple(u2))


def make_log(robot, schedule, duration, seed, noise=NOISE):
    sim = Simulator(robot)
    res = sim.run(InitialState(), schedule, duration, SIM_DT)
    assert res.success, res.message
    c = res.columns()
    idx = np.arange(0, len(c["t"]), int(round(1 / (RATE * SIM_DT))))
    rng = np.random.default_rng(seed)
    cols = {k: c[k][idx] + noise.get(k, 0.0) * rng.standard_normal(idx.size) for k in NOISE}
    log = MeasuredLog(f"steps{duration:g}s", c["t"][idx], np.column_stack([c["U1"][idx], c["U2"][idx]]), cols)
    return log, sim, res, idx


def truth_values(problem):
    return {k: robot_value(default_robot(), k) for k in problem.identify.parameters}


def reaction_errors(fit, sim, res, idx):
    ref = reaction_columns(sim, res)
    out = {}
    for key in REACTIONS:
        if key == "R12":
            a, b = np.hypot(fit["R12_x"], fit["R12_y"]), np.hypot(ref["R12_x"], ref["R12_y"])[idx]
        else:
            a, b = fit[key], ref[key][idx]
        rms_err = float(np.sqrt(np.mean((a - b) ** 2)))
        rms = float(np.sqrt(np.mean(b**2)))
        out[key] = (rms_err, rms)
    return out


# ---- sections ------------------------------------------------------------------------------


def accuracy(seeds: int) -> dict:
    problem = load_problem("identify_demo")
    truth = truth_values(problem)
    robot = robot_with(problem.robot, truth)
    print("## Accuracy: the identify_demo log (12 s, 100 Hz, 1 mm / 2 mrad / 0.03 A), "
          f"{seeds} noise seeds\n")
    ident, rows, z, rerr, times, iters = None, [], [], {k: [] for k in REACTIONS}, [], []
    for seed in range(seeds):
        log, sim, res, idx = make_log(robot, problem.voltages, problem.simulation.duration, 16 + seed)
        if ident is None:
            ident = Identifier(problem, log)
        else:
            ident.set_log(log)
        r = ident.solve(replay=False)
        times.append(r.timings["solve"])
        iters.append(r.iterations)
        for k, v in truth.items():
            p = r.parameters[k]
            z.append((k, (p["value"] - v) / p["std"]))
            if seed == 0:
                rows.append((k, v, p["value"], p["std"], p["value"] - v, (p["value"] - v) / p["std"]))
        for k, (e, rms) in reaction_errors(r.reactions, sim, res, idx).items():
            rerr[k].append((e, rms))
    print("| parameter | true | estimate (seed 16) | std | error | error / std | rms of error/std over the seeds |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    out_rows = []
    for k, v, est, sd, err, zz in rows:
        zr = math.sqrt(np.mean([q**2 for kk, q in z if kk == k]))
        print(f"| {k} | {v:g} | {est:.6g} | {sd:.2g} | {err:+.2g} | {zz:+.2f} | {zr:.2f} |")
        out_rows.append({"key": k, "true": v, "estimate": est, "std": sd, "z": zz, "z_rms": zr})
    print(f"\nsolve: median {np.median(times):.2f} s (min {min(times):.2f}), iterations {min(iters)} to "
          f"{max(iters)}; set-up {ident.setup_time_s:.2f} s\n")
    print("| reaction | rms error | rms of the truth | relative |")
    print("| --- | --- | --- | --- |")
    rea = {}
    for k, vals in rerr.items():
        e = float(np.sqrt(np.mean([a**2 for a, _ in vals])))
        rms = float(np.mean([b for _, b in vals]))
        print(f"| {k} | {e:.3g} | {rms:.3g} | {e / rms:.2e} |")
        rea[k] = {"rms_error": e, "rms": rms}
    print()
    return {"parameters": out_rows, "solve_s": times, "iterations": iters, "reactions": rea}


def one(length: float) -> dict:
    """One fit of a log of ``length`` s (run in its own process by ``scaling``)."""
    problem = load_problem("identify_demo")
    robot = robot_with(problem.robot, truth_values(problem))
    log, _, _, _ = make_log(robot, steps_schedule(length, 7), length, 3)
    with open("/proc/self/statm", encoding="ascii") as fh:
        base_mb = int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    t0 = time.perf_counter()
    ident = Identifier(problem, log)
    setup = time.perf_counter() - t0
    r = ident.solve(replay=False)
    errs = {k: (v["value"] - robot_value(robot, k)) / v["std"] for k, v in r.parameters.items()}
    return {"length": length, "rows": log.rows, "nw": ident.tr.layout.nw, "setup_s": setup,
            "solve_s": r.timings["solve"], "solve_cpu_s": r.timings["solve_cpu"],
            "post_s": r.timings["covariance_and_reactions"], "iterations": r.iterations, "status": r.status,
            "z": errs, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            "base_rss_mb": base_mb}


def scaling(lengths, memory_limit_gb: float | None) -> dict:
    print(f"## Cost against the log's length (100 Hz){' under ulimit -v ' + str(memory_limit_gb) + ' GB' if memory_limit_gb else ''}\n")
    out = []
    for L in lengths:
        def limit():
            if memory_limit_gb:
                b = int(memory_limit_gb * 2**30)
                resource.setrlimit(resource.RLIMIT_AS, (b, b))
        proc = subprocess.run([sys.executable, __file__, "--one", str(L)], capture_output=True, text=True,
                              preexec_fn=limit, env={**os.environ, "OMP_NUM_THREADS": "1"})
        if proc.returncode != 0:
            msg = (proc.stderr.strip().splitlines() or ["?"])[-1]
            print(f"- {L:g} s: exit {proc.returncode}: {msg}")
            out.append({"length": L, "exit": proc.returncode, "message": msg})
            continue
        out.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    ok = [r for r in out if "solve_s" in r]
    if not ok:
        return {"rows": out}
    base = ok[0]
    print("| log [s] | rows | variables | set-up [s] | solve [s] | iterations | solve / iteration [s] | "
          "peak RSS [MB] | fit's memory [MB] | per s of log, x the shortest: set-up, solve / iteration, memory |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in ok:
        per_it = r["solve_s"] / max(r["iterations"], 1)
        b_it = base["solve_s"] / max(base["iterations"], 1)
        f = base["length"] / r["length"]
        mem, bmem = r["peak_rss_mb"] - r["base_rss_mb"], base["peak_rss_mb"] - base["base_rss_mb"]
        print(f"| {r['length']:g} | {r['rows']} | {r['nw']} | {r['setup_s']:.2f} | {r['solve_s']:.2f} | "
              f"{r['iterations']} | {per_it:.3f} | {r['peak_rss_mb']:.0f} | {mem:.0f} | "
              f"{r['setup_s'] * f / base['setup_s']:.2f}, {per_it * f / b_it:.2f}, {mem * f / bmem:.2f} |")
    if len(ok) > 1:
        Ls = np.log([r["length"] for r in ok])
        for key, lab in (("setup_s", "set-up"), ("solve_s", "solve")):
            print(f"\nlog-log slope of {lab} against length: {np.polyfit(Ls, np.log([r[key] for r in ok]), 1)[0]:.2f}", end="")
        per = [r["solve_s"] / max(r["iterations"], 1) for r in ok]
        print(f"; of solve per iteration: {np.polyfit(Ls, np.log(per), 1)[0]:.2f}")
        print("z = (estimate - true) / std: " + "; ".join(
            f"{r['length']:g} s: " + ", ".join(f"{v:+.2f}" for v in r["z"].values()) for r in ok))
    print()
    return {"rows": out}


def smoothing() -> dict:
    problem = load_problem("identify_demo")
    keys = list(problem.identify.parameters) + ["robot.rolling_friction"]
    truth = {**truth_values(problem), "robot.rolling_friction": 0.001}
    robot = robot_with(problem.robot, truth)
    prob = replace(problem, robot=robot_with(problem.robot, {"robot.rolling_friction": 0.002}),
                   identify=replace(problem.identify, parameters=tuple(keys)))
    # both motors off for 1.5 s, three times: the robot coasts to a stop and static friction holds it
    stops = VoltageSchedule((0.0, 1.5, 3.0, 4.5, 6.0, 7.5), (10.0, 0.0, 12.0, 0.0, 8.0, 0.0),
                            (10.0, 0.0, 8.0, 0.0, 12.0, 0.0))
    rolling = steps_schedule(9.5, 5)
    print("## Rolling friction delta among the unknowns: the smooth friction sign tanh(phi'/eps)\n")
    print("| log | eps [rad/s] | delta (true 0.001) | std | (delta - true) / std | noise-free fit: bias of delta "
          "[%] | bias / std | replay: max deviation [mm] | iterations (noisy, noise-free) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    out = []
    for name, sched in (("wheels stop and stick", stops), ("wheels keep rolling", rolling)):
        log, sim, res, idx = make_log(robot, sched, 9.5, 11)
        clean, _, _, _ = make_log(robot, sched, 9.5, 11, noise={})
        stuck = 100.0 * float(np.mean(res.stuck.any(axis=1)))
        for eps in (0.1, 0.01, 0.001):
            r = Identifier(prob, log, overrides={"friction_smoothing": eps}).solve()
            r0 = Identifier(prob, clean, overrides={"friction_smoothing": eps}).solve(replay=False)
            p = r.parameters["robot.rolling_friction"]
            bias = r0.parameters["robot.rolling_friction"]["value"] - 0.001
            zd = (p["value"] - 0.001) / p["std"]
            dev = 1e3 * r.replay["max_position_deviation_m"]
            print(f"| {name} ({stuck:.0f} % of the time stuck) | {eps:g} | {p['value']:.4g} | {p['std']:.2g} | "
                  f"{zd:+.1f} | {100 * bias / 0.001:+.2f} | {bias / p['std']:+.2f} | {dev:.3g} | "
                  f"{r.iterations}, {r0.iterations} |")
            out.append({"log": name, "eps": eps, "delta": p["value"], "std": p["std"], "z": zd,
                        "bias": bias, "replay_mm": dev, "iterations": [r.iterations, r0.iterations],
                        "status": [r.status, r0.status]})
    print()
    return {"rows": out}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", default="accuracy,scaling,smoothing")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--lengths", default="10,60,600")
    ap.add_argument("--memory-limit", type=float, default=None, metavar="GB")
    ap.add_argument("--json", default=None, help="write the results here")
    ap.add_argument("--one", type=float, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one is not None:
        print(json.dumps(one(args.one)))
        return 0
    out = {}
    for sec in args.sections.split(","):
        if sec == "accuracy":
            out["accuracy"] = accuracy(args.seeds)
        elif sec == "scaling":
            out["scaling"] = scaling([float(v) for v in args.lengths.split(",")], args.memory_limit)
        elif sec == "smoothing":
            out["smoothing"] = smoothing()
        else:
            raise SystemExit(f"bench_identify: unknown section {sec!r}")
        sys.stdout.flush()
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
