#!/usr/bin/env python
"""Regenerate the seed paper's Figs. 2-4 from the shipped problems, into one folder.

Writes, into ``--out`` (default ``runs/paper_figures``):

- ``fig2a_path.png``       the path of the seed_turn run, with the turn (eq. 2, 4, 14);
- ``fig2b_snapshots.png``  the platform's outline every 0.5 s along that path;
- ``fig3_speed.png``       the speed V against t, and V colour-coded along the path;
- ``fig4a_road.png``       the road profile h(s) of a rough-road run (eq. 17);
- ``fig4b_load_jump.png``  V(t) during 5 s of acceleration with the load changed at t = 2 s;
- ``captions.md``          what each figure shows and which equations it exercises.

Fig. 4 needs the shipped problems ``load_jump`` and a rough-road problem (a problem with
``disturbances.road``). Until they exist the script says so and writes Figs. 2-3 only; that
is not a failure.

The runs come from the library (:func:`gaussopt.simulation.simulate`); there is no physics
here, only the layout of the figures. Figures use :class:`matplotlib.figure.Figure`
directly, never pyplot, so the script runs headless.

Run from the repository root::

    python scripts/paper_figures.py --out docs/

(with gaussopt installed, or ``PYTHONPATH=src``).
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path

try:
    import gaussopt  # noqa: F401
except ModuleNotFoundError:  # run from a checkout without installing: use ../src
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import numpy as np
from matplotlib import colormaps
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from gaussopt.output.scene import make_run
from gaussopt.output.animation import snapshots_figure
from gaussopt.output.atomic import atomic_write
from gaussopt.output.figures.common import DPI, FIGSIZE, save_figure
from gaussopt.output.figures.run import path_figure
from gaussopt.problem import (
    Problem, ProblemError, load_problem, parse_problem, resolve_problem, shipped_problems,
)
from gaussopt.simulation.simulator import simulate

SNAPSHOT_EVERY = 0.5
"""Time between the outlines of Fig. 2b [s]."""
LOAD_JUMP = "load_jump"
ROUGH_ROAD_NAMES = ("rough_road", "rough_road_bumps", "bumpy_road")
"""Shipped problems tried first for Fig. 4a; else the first shipped problem with a road."""


def _run(problem: Problem) -> dict[str, np.ndarray]:
    """Simulate a problem with the library; return its trajectory columns."""
    if problem.voltages is None or problem.simulation is None:
        raise SystemExit(f"paper_figures: {problem.source}: needs voltages and a simulation section")
    result = simulate(problem)
    if not result.success:
        raise SystemExit(f"paper_figures: {problem.name}: simulation failed: {result.message}")
    return result.columns()


def _shipped(name: str) -> Problem | None:
    """The shipped problem of that name, or None if there is none."""
    try:
        return load_problem(resolve_problem(name))
    except ProblemError:
        return None


def _has_road(problem: Problem) -> bool:
    dist = problem.raw.get("disturbances") if isinstance(problem.raw, dict) else None
    return isinstance(dist, dict) and dist.get("road") is not None


def _rough_road_problem() -> Problem | None:
    for name in ROUGH_ROAD_NAMES:
        p = _shipped(name)
        if p is not None and _has_road(p):
            return p
    for path in shipped_problems():
        try:
            p = load_problem(path)
        except ProblemError:
            continue
        if _has_road(p):
            return p
    return None


def _load_time(problem: Problem) -> float | None:
    """When the payload of ``disturbances.payload`` is put on [s] (the first one if a list)."""
    dist = problem.raw.get("disturbances") if isinstance(problem.raw, dict) else None
    node = dist.get("payload") if isinstance(dist, dict) else None
    if isinstance(node, list):
        node = node[0] if node else None
    value = node.get("time") if isinstance(node, dict) else None
    return float(value) if isinstance(value, (int, float)) else None


# ---- the figures ------------------------------------------------------------------------


def fig2a(problem: Problem, cols: dict[str, np.ndarray]) -> Figure:
    """The library's path figure, with the voltage switches marked on the path."""
    fig = path_figure(cols)
    ax = fig.axes[0]
    t = cols["t"]
    for tk in problem.voltages.breakpoints():
        i = int(np.clip(np.searchsorted(t, tk), 0, t.size - 1))
        U1, U2 = cols["U1"][i], cols["U2"][i]
        ax.plot(cols["x"][i], cols["y"][i], "D", color="C4", ms=7, zorder=6)
        ax.annotate(
            f"t = {tk:g} s: U1/U2 = {U1:g}/{U2:g} V,\nthe turn to the left begins",
            (cols["x"][i], cols["y"][i]), xytext=(-10, 28), textcoords="offset points",
            ha="right", fontsize="small", arrowprops={"arrowstyle": "->", "color": "C4"},
        )
    ax.set_title(f"Fig. 2a: path of A, {problem.name}")
    return fig


def fig3(problem: Problem, cols: dict[str, np.ndarray]) -> Figure:
    """V(t) above, and the path of A coloured by V below (one colour scale for both)."""
    t, V, x, y = cols["t"], cols["V"], cols["x"], cols["y"]
    fig = Figure(figsize=(FIGSIZE[0], FIGSIZE[1] * 1.15), dpi=DPI, layout="constrained")
    ax_v, ax_p = fig.subplots(2, 1, height_ratios=(1.0, 1.4))
    cmap = colormaps["viridis"]
    vmin, vmax = float(np.nanmin(V)), float(np.nanmax(V))
    ax_v.scatter(t, V, c=V, cmap=cmap, vmin=vmin, vmax=vmax, s=2, lw=0)
    ax_v.plot(t, V, color="0.3", lw=0.6, alpha=0.6)
    for tk in problem.voltages.breakpoints():
        ax_v.axvline(tk, color="0.5", ls=":", lw=1.0)
    ax_v.set_xlabel("t [s]")
    ax_v.set_ylabel("V [m/s]")
    ax_v.set_title(f"Fig. 3: speed of A, {problem.name}")
    ax_v.grid(True, alpha=0.4)

    step = max(1, t.size // 2000)
    pts = np.stack([x[::step], y[::step]], axis=1)
    segs = np.stack([pts[:-1], pts[1:]], axis=1)
    vmid = 0.5 * (V[::step][:-1] + V[::step][1:])
    lc = LineCollection(segs, cmap=cmap, lw=3.0)
    lc.set_array(vmid)
    lc.set_clim(vmin, vmax)
    ax_p.add_collection(lc)
    ax_p.plot(x[0], y[0], "o", color="C2", mfc="none", mew=2, ms=9, label="start")
    ax_p.plot(x[-1], y[-1], "s", color="k", ms=5, label="end")
    ax_p.set_aspect("equal", adjustable="datalim")
    ax_p.autoscale_view()
    ax_p.set_xlabel("x [m]")
    ax_p.set_ylabel("y [m]")
    ax_p.grid(True, alpha=0.4)
    ax_p.legend(loc="upper left", fontsize="small")
    cb = fig.colorbar(lc, ax=[ax_v, ax_p], label="V [m/s]", shrink=0.8)
    cb.ax.tick_params(labelsize="small")
    return fig


def fig4a(problem: Problem, cols: dict[str, np.ndarray]) -> Figure:
    """Road height h under the robot against the distance travelled s, and the body's
    heave z when the run has it."""
    fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    s, h = cols["s"], cols["h"]
    ax.plot(s, 1e3 * h, color="0.25", lw=1.0, label="road height h")
    if "z" in cols:
        ax.plot(s, 1e3 * cols["z"], color="C0", lw=1.0, alpha=0.85, label="body heave z (eq. 17)")
    ax.set_xlabel("distance travelled s [m]")
    ax.set_ylabel("height [mm]")
    ax.set_title(f"Fig. 4a: road profile, {problem.name}")
    ax.grid(True, alpha=0.4)
    ax.legend(loc="best", fontsize="small")
    return fig


def without_payload(problem: Problem) -> Problem | None:
    """The same problem with its ``disturbances.payload`` removed (the comparison run of
    Fig. 4b), or None when it has no payload."""
    raw = copy.deepcopy(problem.raw)
    dist = raw.get("disturbances")
    if not isinstance(dist, dict) or "payload" not in dist:
        return None
    del dist["payload"]
    if not dist:
        del raw["disturbances"]
    raw["name"] = f"{problem.name}_without_load"
    return parse_problem(raw, f"{problem.source} (without the payload)")


def fig4b(problem: Problem, cols: dict[str, np.ndarray], t_load: float | None,
          reference: dict[str, np.ndarray] | None = None) -> Figure:
    """V(t) of the load-jump run, the moment of the load change marked; with a
    ``reference`` run (the same problem without the load), that run's V dashed and the
    difference below."""
    fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
    if reference is not None:
        ax_v, ax_d = fig.subplots(2, 1, sharex=True, height_ratios=(2.0, 1.0))
    else:
        ax_v, ax_d = fig.add_subplot(), None
    t, V = cols["t"], cols["V"]
    ax_v.plot(t, V, color="C0", label="V, load changed")
    if reference is not None:
        ax_v.plot(reference["t"], reference["V"], color="0.4", ls="--", lw=1.0, label="V, no load change")
        n = min(t.size, reference["t"].size)
        ax_d.plot(t[:n], 1e3 * (V[:n] - reference["V"][:n]), color="C3")
        ax_d.set_ylabel("difference [mm/s]")
        ax_d.set_xlabel("t [s]")
        ax_d.grid(True, alpha=0.4)
    else:
        ax_v.set_xlabel("t [s]")
    if t_load is not None:
        for ax in filter(None, (ax_v, ax_d)):
            ax.axvline(t_load, color="C3", ls=":", lw=1.0)
        ax_v.annotate(f"load changed at t = {t_load:g} s", (t_load, 0.0), xycoords=("data", "axes fraction"),
                      xytext=(5, 8), textcoords="offset points", color="C3", fontsize="small")
    ax_v.set_ylabel("V [m/s]")
    ax_v.set_title(f"Fig. 4b: acceleration with a load change, {problem.name}")
    ax_v.grid(True, alpha=0.4)
    ax_v.legend(loc="center right", fontsize="small")
    return fig


# ---- captions ---------------------------------------------------------------------------

CAPTIONS = {
    "fig2a_path.png": (
        "Fig. 2a: path of the axle midpoint A in the seed scenario (`seed_turn`: 12 V on both "
        "motors for 2 s, then U1 = 12 V, U2 = 6 V for 3 s, from rest). Triangles point along the "
        "heading psi; the diamond marks the voltage switch at t = 2 s, after which the robot "
        "turns left (U1 > U2: wheel 1, the right-hand wheel, drives harder). Exercises the "
        "rolling constraints (eq. 2), the kinematics x' = V cos psi, y' = V sin psi, psi' = Omega "
        "(eq. 4) and the motor-driven dynamics of V and Omega (eq. 14)."
    ),
    "fig2b_snapshots.png": (
        "Fig. 2b: the platform every 0.5 s along the same path, coloured by time: outline from "
        "behind the driving axle to beyond the casters, wheels 1 (right) and 2 (left) at "
        "y1 = -l and +l, the massless casters at x1 = b, and C1 at x1 = a. The outline stays "
        "tangent to the path of A because the axle cannot slide sideways (the lateral rolling "
        "constraint of eq. 2); the same poses as the animation (`gaussopt animate`)."
    ),
    "fig3_speed.png": (
        "Fig. 3: speed V of A against time (top) and colour-coded along the path (bottom), "
        "one colour scale for both. V rises towards the steady speed at which the drive torque "
        "n c i of the DC motors balances the road resistance (eq. 14, with the armature "
        "circuits and their back-EMF n c phi'), falls when U2 drops to 6 V at t = 2 s (dotted "
        "line) and settles at a lower speed in the turn."
    ),
    "fig4a_road.png": (
        "Fig. 4a: road height h under the robot against the distance travelled s on a rough "
        "road, with the body's vertical displacement z when the run reports it. Exercises the "
        "suspension of eq. 17 (spring-damper between body and road), whose force changes the "
        "normal loads N_k and through them the rolling-friction bounds delta N_k of eq. 16."
    ),
    "fig4b_load_jump.png": (
        "Fig. 4b: speed V during 5 s of acceleration with the load changed abruptly at t = 2 s "
        "(dotted line; `load_jump`), beside the same run without the load change (dashed), and "
        "their difference below. From t = 2 s on the platform's mass, centre of mass and "
        "inertia (the bodies of eq. 9) include the payload, and with them the reduced m and J of "
        "eq. 14 and the normal loads behind the rolling friction of eq. 16; the payload's "
        "mode (`continuous` or `drop`) decides whether V is continuous at the change."
    ),
}

FIG4_NOTE = (
    "Fig. 4 needs the shipped problems `load_jump` and a rough-road problem (a problem file "
    "with `disturbances.road`); they do not exist yet, so Fig. 4 was not drawn."
)


def write_captions(path: Path, written: list[str], fig4_missing: bool) -> Path:
    lines = [
        "# The seed paper's figures, reproduced by gaussopt",
        "",
        "Regenerate with `python scripts/paper_figures.py --out DIR`. Equation numbers are the "
        "seed paper's.",
        "",
    ]
    for name in written:
        lines += [f"## {name}", "", f"![{name}]({name})", "", CAPTIONS[name], ""]
    if fig4_missing:
        lines += ["## Fig. 4", "", FIG4_NOTE, ""]
    text = "\n".join(lines)
    return atomic_write(path, lambda fh: fh.write(text))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/paper_figures", help="output folder (default: runs/paper_figures)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    written: list[str] = []

    def save(fig: Figure, name: str) -> None:
        save_figure(fig, out / name, dpi=DPI)
        written.append(name)
        print(f"  {out / name}")

    seed = load_problem(resolve_problem("seed_turn"))
    cols = _run(seed)
    save(fig2a(seed, cols), "fig2a_path.png")
    snaps = snapshots_figure(make_run(seed.name, cols, seed.raw), SNAPSHOT_EVERY)
    snaps.axes[0].set_title(f"Fig. 2b: the platform every {SNAPSHOT_EVERY:g} s, {seed.name}")
    save(snaps, "fig2b_snapshots.png")
    save(fig3(seed, cols), "fig3_speed.png")

    load_jump, road = _shipped(LOAD_JUMP), _rough_road_problem()
    fig4_missing = load_jump is None or road is None
    if fig4_missing:
        print(f"paper_figures: {FIG4_NOTE}")
    else:
        road_cols = _run(road)
        if "s" in road_cols and "h" in road_cols:
            save(fig4a(road, road_cols), "fig4a_road.png")
        else:
            print(f"paper_figures: {road.name}: the run has no road columns s, h; Fig. 4a not drawn")
        plain = without_payload(load_jump)
        reference = _run(plain) if plain is not None else None
        save(fig4b(load_jump, _run(load_jump), _load_time(load_jump), reference), "fig4b_load_jump.png")

    captions = write_captions(out / "captions.md", written, fig4_missing)
    print(f"  {captions}")
    print(f"paper_figures: {len(written)} figures in {out} ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
