"""Roads of any length and resolution (issue 13): whole-process cost of a run on a long,
finely sampled road against the same run on a flat road, and road generation.

Sections (``--sections``, comma-separated; all by default):

- ``whole``: ``gaussopt simulate`` of a 10 s run (the seed robot at 12 V / 12 V, rolling
  friction on) as a new process, on a flat road (no road section), on a 1 km bumps road
  sampled every 5 mm (``width: 0.05``) and on a 1 km ISO 8608 class C road at 1 cm
  (``step: 0.01``); with a cold compile cache (a new, empty cache folder per run) and a
  warm one; with ``--no-plots`` and with the plots. Wall time and the child's peak RSS
  (``os.wait4``'s ``ru_maxrss``), the minimum / the largest of ``--repeats`` runs taken in
  turn, and their ratios to the flat run measured in the same turn. Bars: at most 1.5x the
  flat run, at most 600 MB.
- ``generate``: making a road and reading all of it window by window (the samples and the
  spline's pieces of every window the compiled loop would read over its length) at 1, 4
  and 40 km, per km; and, at 1 km, the former dense generation written out here (each bump
  masking the whole grid; every harmonic summed at every sample) in the same run.
- ``step``: the compiled loop's cost per step on a road (its window read at every RK4
  stage) against the flat loop's, in one process, CHUNK steps per call, the minimum of
  many calls taken in turn.
- ``scale``: 10x and 100x: runs on 10 km and 100 km roads (bumps at 5 mm, ISO at 1 cm) for
  100 s and 300 s, and 10 s on the longest ISO road the loader takes (350 km: 1e6
  harmonics), ``--no-plots``, each under a virtual-memory limit (``--ulimit-mb``, the
  shell's ``ulimit -v``): wall time, peak RSS, exit code.

    python scripts/bench_road.py                          # everything (about 5 min)
    python scripts/bench_road.py --sections whole --repeats 5
    python scripts/bench_road.py --quick                  # tiny sizes, a smoke test
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "src"))  # this tree's gaussopt, also in the children (PYTHONPATH)

ROBOT = """robot:
  platform: {mass: 60.0, yaw_inertia: 4.0, com_offset: 0.15, wheelbase: 0.60}
  wheels:   {half_track: 0.25, radius: 0.08, mass: 1.5, spin_inertia: 0.005, yaw_inertia: 0.0}
  motors:   {gear_ratio: 20.0, constant: 0.05, resistance: 1.0, inductance: 0.005}
  resistance: {linear: 5.0, angular: 1.0}
  rolling_friction: 0.001
  gravity: 9.81
voltages:
  - {t: 0.0, U1: 12.0, U2: 12.0}
"""
SUSPENSION = "    suspension: {stiffness: 2.0e5, damping: 2.0e3}\n"
ROADS = {
    "flat": None,
    "bumps": ("    kind: bumps\n    amplitude: {{mean: 0.01, std: 0.003}}\n    spacing: {{mean: 0.3, std: 0.1}}\n"
              "    width: 0.05\n    length: {length}\n"),
    "iso8608": "    kind: iso8608\n    class: C\n    step: 0.01\n    length: {length}\n",
}
LABELS = {"flat": "flat road", "bumps": "bumps, 5 mm", "iso8608": "ISO 8608 C, 1 cm"}
TIME_BAR, RSS_BAR_MB = 1.5, 600.0


def problem_text(kind: str, length_m: float, duration_s: float) -> str:
    text = f"name: {kind}\n{ROBOT}simulation: {{duration: {duration_s}, dt: 0.001}}\n"
    if ROADS[kind] is not None:
        text += "disturbances:\n  road:\n" + SUSPENSION + ROADS[kind].format(length=length_m) + "seed: 7\n"
    return text


def run_child(problem: Path, out: Path, cache: Path, plots: bool, limit_mb: float | None = None) -> dict:
    """``gaussopt simulate`` as a new process: wall time [s], peak RSS [MB], exit code."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), *filter(None, [env.get("PYTHONPATH")])])
    env["GAUSSOPT_CACHE_DIR"] = str(cache)
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("MPLBACKEND", "Agg")
    cmd = [sys.executable, "-m", "gaussopt", "simulate", str(problem), "--out", str(out), "--quiet"]
    if not plots:
        cmd.append("--no-plots")

    def limit():
        if limit_mb is not None:
            b = int(limit_mb * 1024 * 1024)
            resource.setrlimit(resource.RLIMIT_AS, (b, b))

    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, preexec_fn=limit)
    err = proc.stderr.read().decode(errors="replace")
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    proc.stderr.close()
    ok = proc.returncode == 0
    if ok:
        summary = json.loads((out / "summary.json").read_text())
        ok = bool(summary.get("success"))
    return {"wall_s": wall, "rss_mb": usage.ru_maxrss / 1024.0, "code": proc.returncode, "ok": ok,
            "error": err.strip().splitlines()[-1] if err.strip() else ""}


# ---- whole process ---------------------------------------------------------------------


def section_whole(tmp: Path, repeats: int, length_m: float, duration_s: float, modes, warm: Path) -> dict:
    files = {}
    for kind in ROADS:
        files[kind] = tmp / f"{kind}.yaml"
        files[kind].write_text(problem_text(kind, length_m, duration_s), encoding="utf-8")
    for kind in ROADS:  # fill the warm cache (compiles each kind's libraries once)
        run_child(files[kind], tmp / "out-warmup", warm, plots=False)
    rows = {}
    for cache, plots in modes:
        for r in range(repeats):
            for kind in ROADS:  # in turn, so that the machine's load falls on all alike
                c = warm if cache == "warm" else tmp / f"cold-{kind}-{r}-{plots}"
                if cache == "cold":
                    shutil.rmtree(c, ignore_errors=True)
                res = run_child(files[kind], tmp / f"out-{kind}", c, plots)
                if cache == "cold":
                    shutil.rmtree(c, ignore_errors=True)
                rows.setdefault((cache, plots, kind), []).append(res)
    print(f"\n## Whole process: gaussopt simulate, {duration_s:g} s run, {length_m:g} m of road "
          f"(min wall / max RSS of {repeats}, in turn)\n")
    print("| cache | plots | road | wall [s] | x flat | peak RSS [MB] | x flat | ok |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    out, met = [], True
    for cache, plots in modes:
        base = rows[(cache, plots, "flat")]
        # ratios per turn (the flat run of the same turn), then the median of the turns
        for kind in ROADS:
            runs = rows[(cache, plots, kind)]
            wall = min(r["wall_s"] for r in runs)
            rss = max(r["rss_mb"] for r in runs)
            ratio = float(np.median([r["wall_s"] / b["wall_s"] for r, b in zip(runs, base)]))
            rss_ratio = rss / max(b["rss_mb"] for b in base)
            ok = all(r["ok"] for r in runs)
            if kind != "flat":
                met &= ratio <= TIME_BAR and rss <= RSS_BAR_MB and ok
            print(f"| {cache} | {'yes' if plots else 'no'} | {LABELS[kind]} | {wall:.2f} | {ratio:.2f} | "
                  f"{rss:.0f} | {rss_ratio:.2f} | {'yes' if ok else 'NO: ' + runs[-1]['error']} |")
            out.append({"cache": cache, "plots": plots, "road": kind, "wall_s": wall, "ratio_to_flat": ratio,
                        "rss_mb": rss, "rss_ratio_to_flat": rss_ratio, "ok": ok})
    print(f"\nbars (at most {TIME_BAR}x the flat run's wall time, median of the turns; at most "
          f"{RSS_BAR_MB:g} MB):", "met" if met else "NOT met")
    return {"rows": out, "met": met}


# ---- generation ---------------------------------------------------------------------------


def dense_bumps(spec, rng):
    """The former generation: every bump masks the whole grid (O(bumps x points))."""
    starts, amps = [], []
    s0 = spec.spacing_mean if spec.start is None else spec.start
    while s0 + spec.width <= spec.length:
        starts.append(s0)
        amps.append(rng.normal(spec.amplitude_mean, spec.amplitude_std))
        s0 += max(rng.normal(spec.spacing_mean, spec.spacing_std), spec.width)
    ds = spec.width / 10.0
    s = np.arange(0.0, spec.length + 0.5 * ds, ds)
    h = np.zeros_like(s)
    for a, st in zip(amps, starts):
        inside = (s >= st) & (s <= st + spec.width)
        h[inside] += a * 0.5 * (1.0 - np.cos(2.0 * np.pi * (s[inside] - st) / spec.width))
    return h


def dense_iso(spec, rng):
    """The former generation: every harmonic at every sample (O(harmonics x points))."""
    from gaussopt.problem.specs import ISO8608_GD0, ISO8608_N0

    n_lo, n_hi = 1.0 / spec.wavelength_max, 1.0 / spec.wavelength_min
    bins = max(int(round((n_hi - n_lo) * spec.length)), 1)
    edges = np.linspace(n_lo, n_hi, bins + 1)
    n = 0.5 * (edges[:-1] + edges[1:])
    amp = np.sqrt(2.0 * ISO8608_GD0[spec.road_class] * ISO8608_N0**2 * (1.0 / edges[:-1] - 1.0 / edges[1:]))
    phase = rng.uniform(0.0, 2.0 * np.pi, size=n.size)
    s = np.arange(0.0, spec.length + 0.5 * spec.step, spec.step)
    h = np.zeros_like(s)
    for k in range(0, n.size, 256):
        h += (amp[k : k + 256, None] * np.cos(2 * np.pi * n[k : k + 256, None] * s[None, :] + phase[k : k + 256, None])).sum(axis=0)
    return h - h[0]


def section_generate(lengths_km, dense: bool) -> dict:
    from gaussopt.model.loop import LOOP_WINDOW
    from gaussopt.problem.specs import BumpsSpec, Iso8608Spec
    from gaussopt.simulation.disturbances import bumps_road, iso8608_road

    specs = {
        "bumps": lambda L: BumpsSpec(0.01, 0.003, 0.3, 0.1, 0.05, length=L),
        "iso8608": lambda L: Iso8608Spec("C", length=L, step=0.01),
    }
    make = {"bumps": bumps_road, "iso8608": iso8608_road}
    print("\n## Road generation: a road read whole, window by window (samples and spline pieces)\n")
    print(f"| road | length [km] | samples | made + read [s] | per km [s] | per km / at {lengths_km[0]:g} km | "
          "former dense [s] | dense / windowed |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    rows = []
    for kind in specs:
        first = None
        for km in lengths_km:
            spec = specs[kind](1000.0 * km)
            t0 = time.perf_counter()
            road = make[kind](spec, np.random.default_rng(1))
            j = 0
            while j < road.n_samples:  # what the loop reads over the whole length
                road.pieces(j, LOOP_WINDOW)
                j += LOOP_WINDOW
            t = time.perf_counter() - t0
            per_km = t / km
            first = first or per_km
            tdense = None
            if dense and km == lengths_km[0]:
                t0 = time.perf_counter()
                (dense_bumps if kind == "bumps" else dense_iso)(spec, np.random.default_rng(1))
                tdense = time.perf_counter() - t0
            print(f"| {LABELS[kind]} | {km:g} | {road.n_samples:,} | {t:.3f} | {per_km:.3f} | {per_km / first:.2f} | "
                  f"{'' if tdense is None else f'{tdense:.3g}'} | {'' if tdense is None else f'{tdense / t:.3g}'} |")
            rows.append({"road": kind, "km": km, "samples": road.n_samples, "seconds": t, "per_km_s": per_km,
                         "dense_s": tdense})
    return {"rows": rows}


# ---- the step ----------------------------------------------------------------------------------


def section_step(rounds: int) -> dict:
    from gaussopt.model.graph import ROAD_WINDOW
    from gaussopt.model.loop import LOOP_WINDOW
    from gaussopt.problem.robot import default_robot
    from gaussopt.problem.specs import BumpsSpec
    from gaussopt.simulation.disturbances import bumps_road
    from gaussopt.model.cache import get_model
    from gaussopt.simulation.simulator import FLAT_TABLE, initial_vector
    from gaussopt.simulation.steploop import CHUNK, compiled_chunk
    from gaussopt.problem import InitialState

    p = default_robot().vector()
    road = bumps_road(BumpsSpec(0.01, 0.003, 0.3, 0.1, 0.05, length=1000.0), np.random.default_rng(7))
    win = road.window(0.0, LOOP_WINDOW, 0.875)
    loops = {"flat road": (compiled_chunk(get_model(2), p), FLAT_TABLE),
             "bumps, 5 mm": (compiled_chunk(get_model(ROAD_WINDOW, False, True), p), (win.grid, win.pieces))}
    x = initial_vector(InitialState(V=0.5, i1=1.0, i2=1.0), default_robot())
    out = {k: (np.zeros((CHUNK, 12)), np.zeros((CHUNK, 3)), np.zeros((CHUNK, 6)), np.zeros((CHUNK, loop.nrow)))
           for k, (loop, _) in loops.items()}
    for loop, _ in loops.values():
        loop.U[:] = 12.0
    best = {k: np.inf for k in loops}
    for _ in range(rounds):
        for k, (loop, (grid, heights)) in loops.items():
            t0 = time.perf_counter()
            for _ in range(10):
                loop.run(x, np.zeros(3), np.zeros(6), p, grid, heights, np.ones(2), 1e-3, *out[k])
            best[k] = min(best[k], (time.perf_counter() - t0) / (10 * CHUNK))
    print(f"\n## The compiled step: {CHUNK} steps per call, the minimum of {rounds} rounds of 10 calls\n")
    print("| loop | per step [us] | x flat |")
    print("| --- | --- | --- |")
    for k in loops:
        print(f"| {k} | {best[k] * 1e6:.3f} | {best[k] / best['flat road']:.2f} |")
    return {"per_step_s": best}


# ---- 10x and 100x -----------------------------------------------------------------------------


def section_scale(tmp: Path, cases, limit_mb: float, cache: Path) -> dict:
    print(f"\n## 10x and 100x: gaussopt simulate --no-plots under ulimit -v {limit_mb:g} MB\n")
    print("| road | length [km] | duration [s] | wall [s] | peak RSS [MB] | exit | ok |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    rows = []
    for kind, km, dur in cases:
        f = tmp / f"scale-{kind}-{km:g}.yaml"
        f.write_text(problem_text(kind, 1000.0 * km, dur), encoding="utf-8")
        run_child(f, tmp / "out-scale", cache, plots=False)  # compile outside the limit's run
        res = run_child(f, tmp / "out-scale", cache, plots=False, limit_mb=limit_mb)
        shutil.rmtree(tmp / "out-scale", ignore_errors=True)
        print(f"| {LABELS[kind]} | {km:g} | {dur:g} | {res['wall_s']:.1f} | {res['rss_mb']:.0f} | {res['code']} | "
              f"{'yes' if res['ok'] else 'NO: ' + res['error']} |")
        rows.append({"road": kind, "km": km, "duration_s": dur, **res})
    return {"rows": rows, "limit_mb": limit_mb}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", default="whole,generate,step,scale")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--ulimit-mb", type=float, default=1024.0, help="virtual-memory limit of the scale runs [MB]")
    ap.add_argument("--json", help="write the results to this file")
    ap.add_argument("--quick", action="store_true",
                    help="tiny sizes, warm runs in the usual compile cache (a smoke test, no figures to read)")
    args = ap.parse_args(argv)
    sections = set(args.sections.split(","))
    results = {}
    with tempfile.TemporaryDirectory(prefix="bench-road-") as tmpdir:
        tmp = Path(tmpdir)
        if args.quick:
            from gaussopt.model.compiled import cache_dir

            warm = cache_dir()
        else:
            warm = tmp / "warm-cache"
        if "whole" in sections:
            if args.quick:
                results["whole"] = section_whole(tmp, 1, 20.0, 0.5, [("warm", False)], warm)
            else:
                modes = [("cold", False), ("warm", False), ("cold", True), ("warm", True)]
                results["whole"] = section_whole(tmp, args.repeats, 1000.0, 10.0, modes, warm)
        if "generate" in sections:
            results["generate"] = section_generate([0.02, 0.08] if args.quick else [1, 4, 40], dense=True)
        if "step" in sections:
            results["step"] = section_step(3 if args.quick else 40)
        if "scale" in sections:
            cases = ([("bumps", 0.1, 0.5)] if args.quick else
                     [("bumps", 10, 100.0), ("iso8608", 10, 100.0), ("bumps", 100, 300.0), ("iso8608", 100, 300.0),
                      ("iso8608", 350, 10.0)])  # the most harmonics the loader takes (1e6)
            results["scale"] = section_scale(tmp, cases, args.ulimit_mb, warm)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
