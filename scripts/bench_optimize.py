#!/usr/bin/env python
"""Benchmark of the voltage optimiser (issue 4): the figure-eight, its scaling in N, the
effect of each IPOPT option and formulation choice, and the schemes.

Sections (``--sections``, default all):

- ``target``   the shipped figure-eight (A = 2 m, 20 s, N = 100, Legendre 3): IPOPT status,
               iterations, wall time (NLP build + solve, and the whole ``Optimizer`` from
               the problem), replay deviation. The targets: Solve_Succeeded in <= 100
               iterations and <= 2 s.
- ``scaling``  N = 25 ... 800 for each scheme (``--schemes``): setup and solve time,
               iterations (per stage of the friction-smoothing continuation), time per
               iteration, and the log-log slope of the solve time in N (<= 1 means no
               worse than linear).
- ``options``  at N = 100, one change at a time against the defaults: IPOPT's own
               defaults, each of ``mu_strategy``, ``nlp_scaling_method``, ``tol``, the MUMPS
               options, the hand scaling of the transcription, the first guess, the
               frame-invariant dynamics and SX expansion. Status, iterations, time, and
               the objective against the default solution's.
- ``schemes``  Legendre and Radau of degree 1 to 5 and Hermite-Simpson at N = 100:
               iterations, time, replay deviation.
- ``problems`` every shipped optimisation problem as it is, with the friction-smoothing
               continuation (the default) and without it (one solve at eps): iterations,
               time, objective, replay deviation.

Times are the best of ``--repeats`` runs. The solve's CPU time (IPOPT runs in one thread) is
printed beside its wall time: on a shared machine it is the steadier measure of the two. Run from the repository root::

    OMP_NUM_THREADS=1 PYTHONPATH=src python scripts/bench_optimize.py            # ~2 min
    OMP_NUM_THREADS=1 PYTHONPATH=src python scripts/bench_optimize.py --quick
    ... --json bench_optimize.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import casadi as ca
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "src"))

from gaussopt.model.graph import build_model  # noqa: E402
from gaussopt.optimal.optimizer import DEFAULT_IPOPT, Optimizer  # noqa: E402
from gaussopt.problem import load_problem, resolve_problem  # noqa: E402

SECTIONS = ("target", "scaling", "options", "schemes", "problems")
SHIPPED = ("figure_eight", "lane_change", "waypoints", "free_timing")

IPOPT_DEFAULTS = {"mu_strategy": "monotone", "nlp_scaling_method": "gradient-based", "tol": 1e-8,
                  "acceptable_tol": 1e-6, "mumps_permuting_scaling": 7, "mumps_pivot_order": 7}
"""IPOPT's own defaults for the options :data:`DEFAULT_IPOPT` sets."""

OPTION_CASES = [
    ("defaults (DEFAULT_IPOPT, scaled, target guess)", {}, {}),
    ("IPOPT's defaults (monotone mu, gradient-based scaling)", {"ipopt": IPOPT_DEFAULTS}, {}),
    ("mu_strategy monotone", {"ipopt": {"mu_strategy": "monotone"}}, {}),
    ("nlp_scaling_method gradient-based", {"ipopt": {"nlp_scaling_method": "gradient-based"}}, {}),
    ("tol 1e-8 (IPOPT's default)", {"ipopt": {"tol": 1e-8}}, {}),
    ("tol 1e-10", {"ipopt": {"tol": 1e-10}}, {}),
    ("no continuation (one solve at eps = 0.01)", {}, {"friction_smoothing_start": 0.01}),
    ("continuation from eps = 0.03", {}, {"friction_smoothing_start": 0.03}),
    ("continuation from eps = 0.3", {}, {"friction_smoothing_start": 0.3}),
    ("mumps_permuting_scaling 7 (MUMPS's automatic choice)", {"ipopt": {"mumps_permuting_scaling": 7}}, {}),
    ("mumps_pivot_order 7 (MUMPS's automatic choice)", {"ipopt": {"mumps_pivot_order": 7}}, {}),
    ("mumps_scaling 0 (no MUMPS scaling)", {"ipopt": {"mumps_scaling": 0}}, {}),
    ("mumps_pivtol 0 (no pivoting)", {"ipopt": {"mumps_pivtol": 0.0}}, {}),
    ("hessian_approximation limited-memory", {"ipopt": {"hessian_approximation": "limited-memory"}}, {}),
    ("first guess: simulation of the feedforward", {}, {"guess": "simulation"}),
    ("first guess: zero (initial state, U = 0)", {}, {"guess": "zero"}),
    ("unscaled transcription (SI variables and rows)", {"scaled": False}, {}),
    ("unscaled + zero guess + IPOPT's defaults", {"scaled": False, "ipopt": IPOPT_DEFAULTS}, {"guess": "zero"}),
    ("unscaled + zero guess + IPOPT's defaults + accel at the true pose",
     {"scaled": False, "at_origin": False, "ipopt": IPOPT_DEFAULTS}, {"guess": "zero"}),
    ("accel at the true pose (no frame invariance)", {"at_origin": False}, {}),
    ("SX expansion of the whole NLP (expand=True)", {"expand": True}, {}),
    ("zero-order voltage hold", {}, {"voltage_hold": "zero_order"}),
]


def best_of(n, fn):
    best = None
    for _ in range(n):
        out = fn()
        if best is None or out["wall_s"] < best["wall_s"]:
            best = out
    return best


def run_case(problem, model, overrides, kwargs, replay=False, max_iter=None):
    kw = dict(kwargs)
    ip = dict(kw.pop("ipopt", {}))
    if max_iter is not None:
        ip.setdefault("max_iter", max_iter)
    t0 = time.perf_counter()
    opt = Optimizer(problem, model=model, overrides=overrides, ipopt=ip, **kw)
    setup = time.perf_counter() - t0
    r = opt.solve(replay=replay)
    wall = time.perf_counter() - t0
    out = {"setup_s": setup, "solve_s": r.solve_time_s, "solve_cpu_s": r.timings["solve_cpu"], "wall_s": wall,
           "iterations": r.iterations,
           "stages": "+".join(str(s["iterations"]) for s in r.stages), "status": r.status, "success": r.success, "objective": r.objective,
           "max_tracking_error_m": r.tracking_errors()[0]}
    if replay and r.replay is not None:
        out["replay_m"] = r.replay.max_position_deviation_m
        out["replay_rad"] = r.replay.max_heading_deviation_rad
        out["replay_s"] = r.timings.get("replay")
    return out


def table(title, head, rows):
    print(f"\n## {title}\n")
    print("| " + " | ".join(head) + " |")
    print("|" + "|".join("---" for _ in head) + "|")
    for row in rows:
        cells = []
        for v in row:
            if isinstance(v, float):
                cells.append(f"{v:.3g}")
            else:
                cells.append(str(v))
        print("| " + " | ".join(cells) + " |")
    sys.stdout.flush()


def section_target(args, problem, model, results):
    def once():
        t0 = time.perf_counter()
        opt = Optimizer(problem, model=model)
        r = opt.solve()
        return {"wall_s": time.perf_counter() - t0, "setup_s": opt.setup_time_s,
                "solve_s": r.solve_time_s, "iterations": r.iterations, "status": r.status,
                "replay_m": r.replay.max_position_deviation_m,
                "replay_rad": r.replay.max_heading_deviation_rad,
                "replay_s": r.timings["replay"], "tracking_max_m": r.tracking_errors()[0],
                "tracking_rms_m": r.tracking_errors()[1], "objective": r.objective}
    b = best_of(args.repeats, once)
    # the whole thing from nothing: model build included
    t0 = time.perf_counter()
    opt = Optimizer(problem)
    opt.solve(replay=False)
    cold = time.perf_counter() - t0
    b["cold_wall_no_replay_s"] = cold
    table("Figure-eight, A = 2 m, 20 s, N = 100, Legendre 3 (targets: <= 100 iterations, <= 2 s)",
          ["status", "iterations", "NLP build s", "solve s", "build+solve+replay s",
           "cold (model+build+solve) s", "replay max dev mm", "replay heading mrad",
           "tracking max mm", "tracking rms mm"],
          [[b["status"], b["iterations"], b["setup_s"], b["solve_s"], b["wall_s"], cold,
            1e3 * b["replay_m"], 1e3 * b["replay_rad"], 1e3 * b["tracking_max_m"], 1e3 * b["tracking_rms_m"]]])
    results["target"] = b


def section_scaling(args, problem, model, results):
    Ns = (25, 50, 100) if args.quick else (25, 50, 100, 200, 400, 800)
    results["scaling"] = {}
    for scheme in args.schemes.split(","):
        rows, recs = [], []
        for N in Ns:
            b = best_of(args.repeats, lambda: run_case(problem, model, {"intervals": N, "scheme": scheme}, {},
                                                       replay=N <= 200))
            b["N"] = N
            recs.append(b)
            rows.append([N, b["setup_s"], b["solve_s"], b["solve_cpu_s"], b["iterations"], b["stages"],
                         b["solve_s"] / max(b["iterations"], 1), b["status"],
                         1e3 * b["replay_m"] if "replay_m" in b else "-"])
        n = np.log([r["N"] for r in recs])

        def slope(v):
            return float(np.polyfit(n, np.log(v), 1)[0])

        its = np.array([max(r["iterations"], 1) for r in recs])
        ts = np.array([r["solve_s"] for r in recs])
        cpu = np.array([r["solve_cpu_s"] for r in recs])
        fit = {"slope_solve": slope(ts), "slope_solve_cpu": slope(cpu), "slope_per_iteration": slope(ts / its),
               "slope_setup": slope([r["setup_s"] for r in recs])}
        table(f"Scaling in N (figure-eight, {scheme}{'' if scheme == 'hermite_simpson' else ' 3'})",
              ["N", "NLP build s", "solve s", "solve CPU s", "iterations", "per stage", "s/iteration", "status",
               "replay mm"], rows)
        print(f"\nlog-log slope in N: solve time {fit['slope_solve']:.2f} (CPU time {fit['slope_solve_cpu']:.2f}), "
              f"time per iteration {fit['slope_per_iteration']:.2f}, NLP build {fit['slope_setup']:.2f} (1 = linear)")
        results["scaling"][scheme] = {"rows": recs, **fit}


def section_options(args, problem, model, results):
    rows, recs = [], []
    ref = None
    for label, kwargs, overrides in OPTION_CASES:
        ov = {"intervals": 100, **overrides}
        try:
            b = best_of(args.repeats, lambda: run_case(problem, model, ov, kwargs, max_iter=args.max_iter))
        except Exception as exc:  # a case that cannot run is a finding too
            b = {"status": f"error: {type(exc).__name__}: {exc}"[:80], "iterations": "-", "solve_s": math.nan,
                 "objective": math.nan, "setup_s": math.nan}
        if ref is None:
            ref = b["objective"]
        dobj = (b["objective"] - ref) / abs(ref) if np.isfinite(b.get("objective", math.nan)) else math.nan
        recs.append({"case": label, **b, "relative_objective_change": dobj})
        rows.append([label, b["status"], b["iterations"], b.get("stages", "-"), b["setup_s"], b["solve_s"],
                     b["solve_s"] / b["iterations"] if isinstance(b["iterations"], int) and b["iterations"] else "-",
                     f"{dobj:+.1e}"])
    table(f"IPOPT options and formulation, figure-eight N = 100 (max_iter {args.max_iter}; one change at a time)",
          ["case", "status", "iterations", "per stage", "NLP build s", "solve s", "s/iteration", "objective vs default"], rows)
    results["options"] = recs


def section_schemes(args, problem, model, results):
    cases = [("legendre", d) for d in (1, 2, 3, 4, 5)] + [("radau", d) for d in (1, 2, 3, 4, 5)] + [("hermite_simpson", 3)]
    if args.quick:
        cases = [("legendre", 3), ("radau", 3), ("hermite_simpson", 3)]
    rows, recs = [], []
    for scheme, d in cases:
        b = best_of(args.repeats, lambda: run_case(problem, model, {"intervals": 100, "scheme": scheme, "degree": d}, {}, replay=True))
        recs.append({"scheme": scheme, "degree": d, **b})
        rows.append([scheme, d, b["status"], b["iterations"], b["setup_s"], b["solve_s"],
                     1e3 * b["replay_m"], 1e3 * b["replay_rad"]])
    table("Schemes at N = 100 (figure-eight)",
          ["scheme", "degree", "status", "iterations", "NLP build s", "solve s", "replay mm", "replay mrad"], rows)
    results["schemes"] = recs


def section_problems(args, problem, model, results):
    rows, recs = [], []
    for name in SHIPPED:
        prob = load_problem(resolve_problem(name))
        eps = prob.optimize.friction_smoothing if getattr(prob, "optimize", None) else 0.01
        for label, ov in (("continuation (default)", {}), ("one solve", {"friction_smoothing_start": eps})):
            b = best_of(args.repeats, lambda: run_case(prob, model, ov, {}, replay=True))
            recs.append({"problem": name, "case": label, **b})
            rows.append([name, label, b["status"], b["iterations"], b["stages"], b["solve_s"], f"{b['objective']:.7g}",
                         1e3 * b["replay_m"], 1e3 * b["replay_rad"]])
    table("Shipped problems, with and without the friction-smoothing continuation",
          ["problem", "case", "status", "iterations", "per stage", "solve s", "objective", "replay mm", "replay mrad"],
          rows)
    results["problems"] = recs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", default=",".join(SECTIONS))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--max-iter", type=int, default=500, help="IPOPT max_iter in the options table")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--schemes", default="legendre,radau,hermite_simpson", help="schemes of the scaling table")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if args.quick:
        args.repeats = 1
    print(f"# bench_optimize: python {platform.python_version()}, casadi {ca.__version__}, "
          f"numpy {np.__version__}, {os.cpu_count()} cpus, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}")
    print(f"DEFAULT_IPOPT = {DEFAULT_IPOPT}")
    problem = load_problem(resolve_problem("figure_eight"))
    model = build_model()
    results = {}
    for name in args.sections.split(","):
        {"target": section_target, "scaling": section_scaling, "options": section_options,
         "schemes": section_schemes, "problems": section_problems}[name](args, problem, model, results)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(results, fh, indent=1, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
