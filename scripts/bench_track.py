#!/usr/bin/env python
"""Benchmark of closed-loop tracking (issue 15): open loop, LQR and MPC on ``track_rough``
(a figure eight over a bumps road with an off-centre payload drop), the MPC's solver
choice, an ensemble of realisations, and how tracking degrades with delay, state noise and
the horizon.

Sections (``--sections``, default all):

- ``controllers`` open loop, LQR and MPC (its default solver) on the problem's seed: rms,
                  max and final tracking error, the controller's time per period (mean,
                  p95, max; wall and CPU), deadline misses. The bars: MPC rms <= 3 cm and at
                  least 4x below the open loop's; MPC p95 within the 50 ms period (aim 5 ms).
- ``solvers``     the MPC solved each period by: the real-time iteration (one Gauss-Newton
                  step, its equality-constrained fast path), the same with qrqp for every
                  step, CasADi's sqpmethod (exact Hessian, qrqp) to convergence, and IPOPT
                  warm-started from the shifted solution. Errors, iterations, times, and the
                  times as ratios to the RTI's, measured interleaved in the same run.
- ``breakdown``   where one RTI period's time goes (best of many calls): the shifted guess,
                  parameters and bounds, the KKT system's evaluation, its sparse QR, and
                  qrqp on the same QP for comparison.
- ``ensemble``    ``--runs`` realisations (default 100) in ``--workers`` processes: the
                  percentiles of the closed and open loop's errors (``--ensemble-noise K``:
                  with K times the base state noise).
- ``delay``       computation delays 0 ... 0.2 s, MPC and LQR.
- ``noise``       state noise at 0, 1/4, 1, 4 times a base (5 mm, 5 mm, 10 mrad, 0.02 m/s,
                  0.02 rad/s, 0.2 A, 0.2 A), MPC and LQR, median over ``--noise-seeds`` seeds.
- ``horizon``     MPC horizons 0.5, 1, 2 s (5, 10, 20 intervals).

The machine is shared: every time is printed with the load average at its start, times are
the median over ``--repeats`` interleaved repeats (and CPU times beside the wall times),
and ratios are taken within a run. Run from the repository root::

    OMP_NUM_THREADS=1 PYTHONPATH=src python scripts/bench_track.py              # ~10 min
    OMP_NUM_THREADS=1 PYTHONPATH=src python scripts/bench_track.py --quick      # ~1 min
    ... --sections controllers,solvers --repeats 5 --json bench_track.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from dataclasses import replace

import casadi as ca
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "src"))

from gaussopt.control.closed_loop import Tracker  # noqa: E402
from gaussopt.control.ensemble import run_track_ensemble  # noqa: E402
from gaussopt.control.mpc import MPC  # noqa: E402
from gaussopt.problem import load_problem  # noqa: E402
from gaussopt.runtime.memory import available_cpus  # noqa: E402

SECTIONS = ("controllers", "solvers", "breakdown", "ensemble", "delay", "noise", "horizon")
BASE_NOISE = (0.005, 0.005, 0.01, 0.02, 0.02, 0.2, 0.2)
"""The base state noise (std of x, y [m], psi [rad], V [m/s], Omega [rad/s], i1, i2 [A])."""


class QrqpEveryStep(MPC):
    """The RTI without its fast path: qrqp solves every period's QP (for the comparison)."""

    def qp_step(self, w0, par, lbx, ubx, fast=True):
        return super().qp_step(w0, par, lbx, ubx, fast=False)


def load() -> str:
    try:
        return "load %.2f" % os.getloadavg()[0]
    except OSError:  # pragma: no cover - not on POSIX
        return "load n/a"


def mm(x: float) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{1e3 * x:.3g}"


def ms(x: float) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{1e3 * x:.3g}"


def table(header, rows) -> None:
    print("| " + " | ".join(header) + " |")
    print("| " + " | ".join("---" for _ in header) + " |")
    for r in rows:
        print("| " + " | ".join(str(c) for c in r) + " |")
    print()


def run_stats(res, period):
    wall, misses = res.log.solve_times(period)
    cpu, _ = res.log.solve_times(period, cpu=True)
    it = np.array(res.log.iterations, dtype=float)
    return {
        "rms_m": res.closed.rms, "max_m": res.closed.max, "final_m": res.closed.final,
        "open_rms_m": res.open.rms, "open_max_m": res.open.max, "open_final_m": res.open.final,
        "solve_mean_s": wall["mean"], "solve_p95_s": wall["p95"], "solve_max_s": wall["max"],
        "cpu_mean_s": cpu["mean"], "cpu_p95_s": cpu["p95"], "cpu_max_s": cpu["max"],
        "deadline_misses": misses, "failed": res.log.failures()[0],
        "iterations_mean": float(it.mean()) if it.size else math.nan,
        "iterations_max": int(it.max()) if it.size else 0, "status": res.status,
    }


def median_of(runs: list[dict], key: str) -> float:
    return float(np.median([r[key] for r in runs]))


class Bench:
    def __init__(self, args):
        self.args = args
        self.problem = load_problem(args.problem)
        self.out: dict = {"machine": {"python": platform.python_version(), "casadi": ca.__version__,
                                      "cpus": available_cpus(), "platform": platform.platform()}}
        t0 = time.perf_counter()
        self.base = Tracker(self.problem)
        self.plan_s = time.perf_counter() - t0
        self.period = self.base.control.period
        print(f"# bench_track: {self.problem.name} ({self.problem.source}), seed {self.problem.seed}, "
              f"period {1e3 * self.period:g} ms, plan made in {self.plan_s:.2f} s "
              f"({self.base.plan.info['status']}, replay deviation "
              f"{mm(self.base.plan.info['replay_max_deviation_m'])} mm)\n")

    def tracker(self, **control) -> Tracker:
        return Tracker(self.problem, plan=self.base.plan, nominal=self.base.nominal,
                       control=replace(self.base.control, **control))

    def repeat(self, trackers: dict[str, Tracker], repeats: int, seed=None) -> dict[str, list[dict]]:
        """Each tracker run ``repeats`` times, interleaved (so that a load spike hits all)."""
        runs: dict[str, list[dict]] = {k: [] for k in trackers}
        for _ in range(repeats):
            for k, tr in trackers.items():
                runs[k].append(run_stats(tr.run(seed, keep=False), self.period))
        return runs

    # ---- sections ----------------------------------------------------------------------
    def controllers(self):
        print(f"## Controllers ({load()})\n")
        trackers = {"open loop (the plan's voltages)": self.tracker(kind="open_loop"),
                    "LQR (time-varying, about the plan)": self.tracker(kind="lqr"),
                    f"MPC ({self.base.control.solver})": self.base}
        runs = self.repeat(trackers, self.args.repeats)
        rows, data = [], {}
        for name, rs in runs.items():
            r0 = rs[0]
            d = {k: median_of(rs, k) for k in ("solve_mean_s", "solve_p95_s", "solve_max_s", "cpu_p95_s")}
            d.update({k: r0[k] for k in ("rms_m", "max_m", "final_m", "status")})
            d["deadline_misses"] = max(r["deadline_misses"] for r in rs)
            data[name] = d
            rows.append((name, mm(d["rms_m"]), mm(d["max_m"]), mm(d["final_m"]),
                         f"{runs[name][0]['open_rms_m'] / d['rms_m']:.3g}x" if d["rms_m"] > 0 else "-",
                         ms(d["solve_mean_s"]), ms(d["solve_p95_s"]), ms(d["solve_max_s"]), ms(d["cpu_p95_s"]),
                         d["deadline_misses"]))
        table(("controller", "rms [mm]", "max [mm]", "final [mm]", "open rms / rms", "solve mean [ms]",
               "p95 [ms]", "max [ms]", "CPU p95 [ms]", "deadline misses"), rows)
        mpc = data[f"MPC ({self.base.control.solver})"]
        open_rms = next(iter(runs.values()))[0]["open_rms_m"]
        print(f"Bars: MPC rms {mm(mpc['rms_m'])} mm <= 30 mm: {'met' if mpc['rms_m'] <= 0.03 else 'NOT met'}; "
              f"open loop / MPC rms = {open_rms / mpc['rms_m']:.3g} >= 4: "
              f"{'met' if open_rms >= 4 * mpc['rms_m'] else 'NOT met'}; MPC p95 {ms(mpc['solve_p95_s'])} ms "
              f"<= 50 ms: {'met' if mpc['solve_p95_s'] <= 0.05 else 'NOT met'} (aim 5 ms: "
              f"{'met' if mpc['solve_p95_s'] <= 0.005 else 'not met'}).\n")
        self.out["controllers"] = data

    def solvers(self):
        print(f"## MPC solvers ({load()})\n")
        trackers = {"rti": self.tracker(solver="rti")}
        slow = self.tracker(solver="rti")
        slow.controller = QrqpEveryStep(slow.nominal, slow.plan, slow.control, slow.settings)
        trackers["rti, qrqp every period"] = slow
        trackers["sqp (sqpmethod + qrqp)"] = self.tracker(solver="sqp")
        trackers["ipopt (warm start)"] = self.tracker(solver="ipopt")
        runs = self.repeat(trackers, self.args.repeats)
        base = runs["rti"]
        rows, data = [], {}
        for name, rs in runs.items():
            d = {k: median_of(rs, k) for k in ("solve_mean_s", "solve_p95_s", "solve_max_s", "cpu_mean_s")}
            ratios = [r["solve_mean_s"] / b["solve_mean_s"] for r, b in zip(rs, base)]
            ratios95 = [r["solve_p95_s"] / b["solve_p95_s"] for r, b in zip(rs, base)]
            d.update({k: rs[0][k] for k in ("rms_m", "max_m", "iterations_mean", "iterations_max", "failed")})
            d["mean_ratio"], d["p95_ratio"] = float(np.median(ratios)), float(np.median(ratios95))
            data[name] = d
            rows.append((name, mm(d["rms_m"]), mm(d["max_m"]), f"{d['iterations_mean']:.2g}", d["iterations_max"],
                         ms(d["solve_mean_s"]), ms(d["solve_p95_s"]), ms(d["solve_max_s"]), ms(d["cpu_mean_s"]),
                         f"{d['mean_ratio']:.2f}", f"{d['p95_ratio']:.2f}", d["failed"]))
        table(("solver", "rms [mm]", "max [mm]", "iterations mean", "max", "mean [ms]", "p95 [ms]", "max [ms]",
               "CPU mean [ms]", "mean / rti", "p95 / rti", "failed"), rows)
        self.out["solvers"] = data

    def breakdown(self):
        print(f"## One RTI period ({load()})\n")
        mpc: MPC = self.base.controller
        mpc.reset()
        t0 = 8.0
        z = self.base.plan.state(np.array([t0]))[:, 0] + np.array([0.01, -0.01, 0.02, 0, 0, 0, 0])
        U = self.base.plan.voltages(np.array([t0]))[0]
        mpc.step(t0 - self.period, z, U)
        n = 200 if not self.args.quick else 50

        def best(f):
            f()
            times = []
            for _ in range(n):
                a = time.perf_counter()
                f()
                times.append(time.perf_counter() - a)
            return min(times), float(np.median(times))

        w0 = mpc.guess(t0)
        par = mpc.parameters(t0)
        lbx, ubx = mpc.bounds(z, U)
        d = (lbx - w0)[mpc._fixed]  # noqa: SLF001 - the bench looks inside
        K, r, _, _ = mpc._kkt(w0, par, d)  # noqa: SLF001
        parts = {
            "shifted guess": best(lambda: mpc.guess(t0)),
            "parameters and bounds": best(lambda: (mpc.parameters(t0), mpc.bounds(z, U))),
            "KKT system (SX, evaluated)": best(lambda: mpc._kkt(w0, par, d)),  # noqa: SLF001
            "its sparse QR and solve": best(lambda: mpc._linsol.solve(K, r)),  # noqa: SLF001
            "qrqp on the same QP instead": best(lambda: mpc.qp_step(w0, par, lbx, ubx, fast=False)),
            "whole step (MPC.step)": best(lambda: mpc.step(t0, z, U)),
        }
        table(("part", "best [ms]", "median [ms]"), [(k, ms(a), ms(b)) for k, (a, b) in parts.items()])
        self.out["breakdown"] = {k: {"best_s": a, "median_s": b} for k, (a, b) in parts.items()}

    def ensemble(self):
        runs = self.args.runs
        workers = self.args.workers or available_cpus()
        scale = self.args.ensemble_noise
        noise = tuple(scale * v for v in BASE_NOISE)
        what = f", state noise {scale:g} x the base" if scale else ""
        print(f"## Ensemble: {runs} realisations, MPC ({self.base.control.solver}){what}, {workers} workers "
              f"({load()})\n")
        ens = run_track_ensemble(self.problem, self.base.plan, runs, workers=workers, nominal=self.base.nominal,
                                 control=replace(self.base.control, noise=noise))
        info = ens.summary()
        dist = info["distributions"]
        rows = []
        for key, label in (("rms_m", "rms, closed loop"), ("max_m", "max, closed loop"),
                           ("open_loop_rms_m", "rms, open loop"), ("open_loop_max_m", "max, open loop")):
            d = dist[key]
            rows.append((label, *(mm(d[p]) for p in ("p5", "p25", "p50", "p75", "p95")), mm(d["max"])))
        d = dist["solve_p95_s"]
        rows.append(("per-run p95 solve time [ms]", *(ms(d[p]) for p in ("p5", "p25", "p50", "p75", "p95")), ms(d["max"])))
        table(("quantity [mm]", "p5", "p25", "p50", "p75", "p95", "max"), rows)
        imp = info["improvement_rms"]
        print(f"{info['succeeded']} of {info['runs']} runs succeeded in {ens.wall_time_s:.1f} s "
              f"({info['runs_per_s']:.3g} runs/s); open / closed rms: median {imp['p50']:.3g}, min {imp['min']:.3g}; "
              f"deadline misses {info['deadline_misses']}, failed solves {info['failed_solves']}.\n")
        self.out["ensemble"] = info

    def delay(self):
        print(f"## Delay ({load()})\n")
        delays = (0.0, 0.01, 0.025, 0.05, 0.1, 0.2) if not self.args.quick else (0.0, 0.05)
        rows, data = [], []
        for dly in delays:
            row = [f"{1e3 * dly:g}"]
            rec = {"delay_s": dly}
            for kind in ("mpc", "lqr"):
                res = self.tracker(kind=kind, delay=dly).run(keep=False)
                rec[kind] = {"rms_m": res.closed.rms, "max_m": res.closed.max, "status": res.status}
                row += [mm(res.closed.rms), mm(res.closed.max)]
            rows.append(row)
            data.append(rec)
        table(("delay [ms]", "MPC rms [mm]", "MPC max [mm]", "LQR rms [mm]", "LQR max [mm]"), rows)
        self.out["delay"] = data

    def noise(self):
        print(f"## State noise ({load()})\n")
        scales = (0.0, 0.25, 1.0, 4.0) if not self.args.quick else (0.0, 1.0)
        seeds = range(self.args.noise_seeds)
        rows, data = [], []
        for sc in scales:
            noise = tuple(sc * v for v in BASE_NOISE)
            row = [f"{sc:g}"]
            rec = {"scale": sc, "noise": noise}
            for kind in ("mpc", "lqr"):
                tr = self.tracker(kind=kind, noise=noise)
                rs = [tr.run(self.problem.seed + k, keep=False) for k in seeds]
                rec[kind] = {"rms_m": float(np.median([r.closed.rms for r in rs])),
                             "max_m": float(np.median([r.closed.max for r in rs])),
                             "failed": sum(r.log.failures()[0] for r in rs)}
                row += [mm(rec[kind]["rms_m"]), mm(rec[kind]["max_m"])]
            rows.append(row)
            data.append(rec)
        print("Base noise (std): x, y 5 mm; psi 10 mrad; V, Omega 0.02 m/s, rad/s; i1, i2 0.2 A. "
              f"Median over {len(seeds)} seeds.\n")
        table(("noise scale", "MPC rms [mm]", "MPC max [mm]", "LQR rms [mm]", "LQR max [mm]"), rows)
        self.out["noise"] = data

    def horizon(self):
        print(f"## MPC horizon ({load()})\n")
        cases = ((0.5, 5), (1.0, 10), (2.0, 20)) if not self.args.quick else ((0.5, 5), (1.0, 10))
        rows, data = [], []
        for H, N in cases:
            tr = Tracker(self.problem, plan=self.base.plan, nominal=self.base.nominal,
                         control=replace(self.base.control, horizon=H, intervals=N))
            res = tr.run(keep=False)
            st = run_stats(res, self.period)
            rows.append((f"{H:g}", N, mm(st["rms_m"]), mm(st["max_m"]), ms(st["solve_mean_s"]), ms(st["solve_p95_s"])))
            data.append({"horizon_s": H, "intervals": N, **st})
        table(("horizon [s]", "intervals", "rms [mm]", "max [mm]", "solve mean [ms]", "p95 [ms]"), rows)
        self.out["horizon"] = data


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="track_rough")
    ap.add_argument("--sections", default=",".join(SECTIONS))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--noise-seeds", type=int, default=3)
    ap.add_argument("--ensemble-noise", type=float, default=0.0,
                    help="the ensemble's state noise, as a multiple of the base noise (default 0)")
    ap.add_argument("--quick", action="store_true", help="tiny sizes (a smoke test)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    if args.quick:
        args.repeats, args.runs, args.noise_seeds = 1, min(args.runs, 2), 1
    wanted = [s.strip() for s in args.sections.split(",") if s.strip()]
    bad = [s for s in wanted if s not in SECTIONS]
    if bad:
        ap.error(f"--sections: unknown {bad} (expected some of {', '.join(SECTIONS)})")
    bench = Bench(args)
    for name in wanted:
        getattr(bench, name)()
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(bench.out, fh, indent=2, default=lambda o: None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
