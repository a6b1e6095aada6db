"""Moving pictures of a run: the animation counterpart of :mod:`gaussopt.output.figures`.

:func:`write_animation` draws the platform moving along its path and writes a GIF
(matplotlib's animation machinery with the Pillow writer) or an MP4 (the ffmpeg writer,
when ffmpeg is installed). :func:`snapshots_figure` is its static form: the outline drawn
at regular times along the path (the seed's Fig. 2b).

Besides :mod:`gaussopt.output.figures`, this is the only gaussopt module that imports
matplotlib. Like it, it builds :class:`matplotlib.figure.Figure` objects directly and never
imports ``pyplot``, so it runs headless whatever the backend.

What is drawn, in the conventions of the README (world frame x y with z up; platform frame
A x1 y1, x1 forward, y1 to the left): the platform as a rectangular outline from a bit
behind the driving axle to a bit beyond the casters; the driving wheels as rectangles of
length 2r along the heading, wheel 1 at y1 = -l (right-hand side) and wheel 2 at
y1 = +l, each labelled with its number (drawn red while held by rolling friction); the
massless casters as circles at (b, -+l); C1, the centre of mass, at (a, 0); a heading
arrow; the path of A so far (and the whole path, faint); the time. With ``reactions.csv``:
the ground's forces on the wheels, traction along the heading (+ forward) and lateral
along y1 (+ left), each kind to its own scale for the whole run (its largest arrow is
:data:`gaussopt.output.scene.FORCE_ARROW_MAX` long; the legend gives both scales). With road
columns (``s``, ``h``): a strip below with the road profile h(s) and the robot's current s. With a payload in the problem:
the payload on the platform from the time it is put on. With the reference columns of an
optimised run (``x_ref``, ``y_ref``): the target path, dashed, and the target point now.

The geometry, the frame schedule and the force scale come from :mod:`gaussopt.output.scene`,
which has no matplotlib in it.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib import rc_context, rcParams
from matplotlib.animation import FFMpegWriter, PillowWriter
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, FancyArrow, Patch, Polygon

from .scene import (
    DEFAULT_FPS,
    DEFAULT_MAX_FRAMES,
    FORCE_ARROW_MAX,
    AnimationError,
    FrameSchedule,
    Run,
    force_peak,
    force_scale,
    frame_schedule,
    platform_parts,
    resample_run,
    to_world,
)
from .atomic import atomic_path

__all__ = [
    "ANIMATION_DPI",
    "ANIMATION_FIGSIZE",
    "FORMATS",
    "AnimationResult",
    "frame_figure",
    "snapshots_figure",
    "write_animation",
]

ANIMATION_FIGSIZE = (6.4, 4.8)
"""Size of a video frame [in]."""
ANIMATION_DPI = 80
"""Resolution of a video frame [dots per inch]: 512 x 384 pixels, which keeps a GIF of
100 frames near 1 MB."""
FORMATS = ("gif", "mp4")
FOLLOW_FACTOR = 12.0
"""When the run's extent exceeds this many platform lengths, the view follows the robot
(a window of :data:`FOLLOW_WINDOW` platform lengths) instead of showing the whole path."""
FOLLOW_WINDOW = 5.0
KEY_ROOM = 0.18
"""Longest scale-key arrow, as a fraction of the figure's width."""
PATH_POINTS = 2000
"""Most points of the drawn path (it is decimated beyond that)."""

OUTLINE_EDGE, OUTLINE_FACE = "#1f3b73", "#c9d7f0"
WHEEL_COLOR, STUCK_COLOR = "0.1", "#d62728"
TRACTION_COLOR, LATERAL_COLOR = "#2ca02c", "#9467bd"
PAYLOAD_COLOR = "#ff7f0e"
C1_COLOR = "#e6b800"
TARGET_COLOR = "#d62728"


@dataclass(frozen=True)
class AnimationResult:
    """What :func:`write_animation` wrote."""

    path: Path
    format: str
    n_frames: int
    fps: float
    """Frames per second of the video."""
    video_duration_s: float
    speedup: float
    """Simulated seconds per second of video."""
    bytes: int
    wall_time_s: float


# ---- the drawing of one robot pose -------------------------------------------------------


class _Robot:
    """The artists of the robot at one pose, movable with :meth:`place`."""

    def __init__(self, ax, run: Run, *, labels: bool = True, forces: bool = True,
                 edge=OUTLINE_EDGE, face=OUTLINE_FACE, alpha: float | None = None,
                 zorder: float = 3.0):
        g = run.geometry
        self.parts = platform_parts(g)
        self.run = run
        z = zorder
        self.outline = Polygon(self.parts["outline"], closed=True, facecolor=face, edgecolor=edge,
                               lw=1.4, alpha=alpha, zorder=z)
        self.wheels = [
            Polygon(self.parts[f"wheel{k}"], closed=True, facecolor=WHEEL_COLOR,
                    edgecolor=WHEEL_COLOR, lw=0.5, alpha=alpha, zorder=z + 0.2)
            for k in (1, 2)
        ]
        self.casters = [
            Circle((0.0, 0.0), g.caster_radius, facecolor="white", edgecolor="0.2", lw=1.0,
                   alpha=alpha, zorder=z + 0.2)
            for _ in range(2)
        ]
        for p in (self.outline, *self.wheels, *self.casters):
            ax.add_patch(p)
        (self.c1,) = ax.plot([], [], "o", ms=6, mfc=C1_COLOR, mec="k",
                             mew=0.8, alpha=alpha, zorder=z + 0.4)
        (self.a,) = ax.plot([], [], ".", ms=4, color="k", alpha=alpha, zorder=z + 0.4)
        self.labels = []
        if labels:
            self.labels = [
                ax.text(0.0, 0.0, str(k), ha="center", va="center", fontsize=9,
                        fontweight="bold", color=WHEEL_COLOR, zorder=z + 0.5)
                for k in (1, 2)
            ]
        head = self.parts["heading"]
        length = float(head[1, 0] - head[0, 0])
        self.heading = FancyArrow(0.0, 0.0, length, 0.0, width=0.02 * length + 0.25 * g.wheel_width,
                                  head_width=0.35 * length, head_length=0.3 * length,
                                  length_includes_head=True, color=OUTLINE_EDGE, alpha=alpha,
                                  zorder=z + 0.3)
        ax.add_patch(self.heading)
        self.payload_patches = []
        for pl in run.payloads:
            side = 0.45 * g.l
            local = np.array(pl.position) + side / 2 * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]])
            patch = Polygon(local, closed=True, facecolor=PAYLOAD_COLOR, edgecolor="k", lw=0.8,
                            alpha=0.85 * (1.0 if alpha is None else alpha), zorder=z + 0.25,
                            visible=False)
            ax.add_patch(patch)
            label = ax.text(0.0, 0.0, f"{pl.mass:g} kg", fontsize=7, ha="center", va="center",
                            color="k", zorder=z + 0.7, visible=False) if labels else None
            self.payload_patches.append((pl, local, patch, label))
        self.scales = (force_scale(run.reactions, "traction"), force_scale(run.reactions, "lateral"))
        self.quivers = []
        if forces and run.reactions is not None:
            zero = np.zeros(2)
            for kind, scale, color in (("traction", self.scales[0], TRACTION_COLOR),
                                       ("lateral", self.scales[1], LATERAL_COLOR)):
                # force_scale gives a kind that is (numerically) zero all along the scale of
                # both kinds; only a run without any force needs a stand-in
                scale = scale or 1.0
                q = ax.quiver(zero, zero, zero, zero, color=color, angles="xy", scale_units="xy",
                              scale=1.0 / scale, width=0.006, headwidth=3.5, headlength=4.0,
                              headaxislength=3.5, minlength=0.0, zorder=z + 0.6)
                self.quivers.append((kind, scale, q))

    def place(self, i: int) -> None:
        """Move every artist to sample ``i`` of the run."""
        tr = self.run.traj
        x, y, psi = float(tr["x"][i]), float(tr["y"][i]), float(tr["psi"][i])
        P = self.parts
        self.outline.set_xy(to_world(P["outline"], x, y, psi))
        for k, w in enumerate(self.wheels, start=1):
            w.set_xy(to_world(P[f"wheel{k}"], x, y, psi))
            stuck = tr.get(f"stuck{k}")
            color = STUCK_COLOR if stuck is not None and stuck[i] > 0.5 else WHEEL_COLOR
            w.set_facecolor(color)
            w.set_edgecolor(color)
        for c, p in zip(self.casters, to_world(P["casters"], x, y, psi)):
            c.set_center(tuple(p))
        c1 = to_world(P["C1"], x, y, psi)
        self.c1.set_data([c1[0]], [c1[1]])
        self.a.set_data([x], [y])
        for k, text in enumerate(self.labels, start=1):
            text.set_position(tuple(to_world(P[f"label{k}"], x, y, psi)))
        tail, tip = to_world(P["heading"], x, y, psi)
        self.heading.set_data(x=tail[0], y=tail[1], dx=tip[0] - tail[0], dy=tip[1] - tail[1])
        t = float(tr["t"][i])
        for pl, local, patch, label in self.payload_patches:
            on = t >= pl.time
            patch.set_visible(on)
            if on:
                patch.set_xy(to_world(local, x, y, psi))
            if label is not None:
                label.set_visible(on)
                if on:  # just above the payload on the screen, whatever the heading
                    side = float(np.ptp(local[:, 0]))
                    cx, cy = to_world(local.mean(axis=0), x, y, psi)
                    label.set_position((cx, cy + 1.1 * side))
        if self.quivers:
            rc = self.run.reactions
            centres = to_world(np.stack([P["wheel1"].mean(axis=0), P["wheel2"].mean(axis=0)]), x, y, psi)
            c, s = math.cos(psi), math.sin(psi)
            ftr = np.array([rc["F_trac1"][i], rc["F_trac2"][i]], dtype=float)
            flat = np.array([rc["F_lat1"][i], rc["F_lat2"][i]], dtype=float)
            ftr, flat = np.nan_to_num(ftr), np.nan_to_num(flat)
            (_, _, traction), (_, _, lateral) = self.quivers
            traction.set_offsets(centres)
            traction.set_UVC(ftr * c, ftr * s)  # along +x1
            lateral.set_offsets(centres)
            lateral.set_UVC(-flat * s, flat * c)  # along +y1


def _pose_points(run: Run, i: int, scales: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Every drawn point of the pose at sample ``i`` (outline, wheel labels, heading arrow,
    and with ``scales`` (traction, lateral) [m/N] the force arrows' tips), world frame,
    shape (k, 2): what the view's limits must hold."""
    tr = run.traj
    x, y, psi = float(tr["x"][i]), float(tr["y"][i]), float(tr["psi"][i])
    P = platform_parts(run.geometry)
    pts = [P["outline"], P["label1"][None], P["label2"][None], P["heading"]]
    if any(scales) and run.reactions is not None:
        rc = run.reactions
        for k in (1, 2):
            centre = P[f"wheel{k}"].mean(axis=0)
            ftr = float(np.nan_to_num(rc[f"F_trac{k}"][i]))
            flat = float(np.nan_to_num(rc[f"F_lat{k}"][i]))
            pts.append(np.array([centre + [scales[0] * ftr, 0.0], centre + [0.0, scales[1] * flat]]))
    return to_world(np.concatenate(pts), x, y, psi)


def _decimate(n: int, target: int = PATH_POINTS) -> np.ndarray:
    """Indices of at most ``target`` evenly spaced samples out of ``n``, first and last kept."""
    if n <= target:
        return np.arange(n)
    return np.unique(np.rint(np.linspace(0, n - 1, target)).astype(int))


def _view_limits(run: Run, indices: np.ndarray, margin: float,
                 scales: tuple[float, float] = (0.0, 0.0)) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) [m] holding the whole path and the robot at the given samples."""
    pts = np.concatenate([_pose_points(run, int(i), scales) for i in indices])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    tr = run.traj
    path = np.stack([tr["x"], tr["y"]], axis=1)
    if run.target:
        path = np.concatenate([path, np.stack([tr["x_ref"], tr["y_ref"]], axis=1)])
    path = path[np.all(np.isfinite(path), axis=1)]
    if path.size:
        pts = np.concatenate([pts, path])
    if not pts.size:
        return -1.0, 1.0, -1.0, 1.0
    lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def _fit_aspect(limits, box_aspect: float):
    """Widen x or y limits so that one metre is as long on both axes (box_aspect = height /
    width of the axes box in display units)."""
    x0, x1, y0, y1 = limits
    w, h = x1 - x0, y1 - y0
    if h / w < box_aspect:
        grow = (w * box_aspect - h) / 2
        y0, y1 = y0 - grow, y1 + grow
    else:
        grow = (h / box_aspect - w) / 2
        x0, x1 = x0 - grow, x1 + grow
    return x0, x1, y0, y1


# ---- the animation ----------------------------------------------------------------------


class _Scene:
    """A video frame: the plan view, the text line, the legend and (with a road) the road
    strip, with :meth:`show` moving everything to one sample."""

    def __init__(self, run: Run, schedule_idx: np.ndarray, figsize=ANIMATION_FIGSIZE, dpi=ANIMATION_DPI):
        self.run = run
        tr = run.traj
        self.fig = Figure(figsize=figsize, dpi=dpi)
        FigureCanvasAgg(self.fig)
        legend_h = 0.12
        road_h = 0.15 if run.road else 0.0
        top = 0.89
        bottom = legend_h + 0.08 + (road_h + 0.08 if run.road else 0.0)
        self.ax = self.fig.add_axes((0.1, bottom, 0.86, top - bottom))
        ax = self.ax
        ax.grid(True, alpha=0.35, lw=0.6)
        ax.set_xlabel("x [m]", labelpad=1)
        ax.set_ylabel("y [m]", labelpad=1)
        ax.tick_params(labelsize=8)

        self.path_idx = _decimate(tr["t"].size)
        px, py = tr["x"][self.path_idx], tr["y"][self.path_idx]
        ax.plot(px, py, color="0.78", lw=1.0, zorder=1)
        (self.trail,) = ax.plot([], [], color="C0", lw=1.6, zorder=2)
        self.target = None
        if run.target:  # an optimisation's reference path (x_ref, y_ref)
            ax.plot(tr["x_ref"][self.path_idx], tr["y_ref"][self.path_idx], color=TARGET_COLOR,
                    ls="--", lw=1.0, zorder=1.5)
            (self.target,) = ax.plot([], [], "x", color=TARGET_COLOR, ms=7, mew=1.8, zorder=6)
        self.robot = _Robot(ax, run)

        g = run.geometry
        scales = tuple(q[1] for q in self.robot.quivers) or (0.0, 0.0)
        limits = _view_limits(run, schedule_idx, 0.15 * g.length, scales)
        extent = max(limits[1] - limits[0], limits[3] - limits[2])
        self.follow = extent > FOLLOW_FACTOR * g.length
        self.fig.canvas.draw()  # sizes the axes box
        bbox = ax.get_window_extent()
        self.box_aspect = bbox.height / bbox.width
        if self.follow:
            half = FOLLOW_WINDOW * g.length / 2
            self.window = _fit_aspect((-half, half, -half, half), self.box_aspect)
        else:
            x0, x1, y0, y1 = _fit_aspect(limits, self.box_aspect)
            ax.set_xlim(x0, x1)
            ax.set_ylim(y0, y1)
        ax.set_aspect("equal", adjustable="box")
        ax.set_autoscale_on(False)

        self.fig.text(0.1, 0.965, run.name, ha="left", va="center", fontsize=10, fontweight="bold")
        self.speed = self.fig.text(0.96, 0.965, "", ha="right", va="center", fontsize=8, color="0.3")
        self.title = self.fig.text(0.1, 0.925, "", ha="left", va="center", fontsize=8,
                                   family="monospace")
        self._legend(legend_h)
        self.road = None
        if run.road:
            self._road_strip(legend_h + 0.075, road_h)

    def _legend(self, height: float) -> None:
        """The legend of the parts (bottom left) and the force scale keys (bottom right)."""
        handles = [
            Line2D([], [], color="C0", lw=1.6, label="path of A"),
            Line2D([], [], ls="", marker="o", ms=6, mfc=C1_COLOR, mec="k", label="C1 (centre of mass)"),
            Patch(facecolor=WHEEL_COLOR, label="wheel (1 right, 2 left)"),
            Patch(facecolor=STUCK_COLOR, label="wheel held by friction"),
        ]
        if self.run.payloads:
            handles.append(Patch(facecolor=PAYLOAD_COLOR, edgecolor="k", label="payload"))
        if self.run.target:
            handles.append(Line2D([], [], color=TARGET_COLOR, ls="--", marker="x", mew=1.5,
                                  label="target path, target now"))
        width = 0.56 if self.robot.quivers else 0.98
        self.fig.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.01, 0.0, width, height),
                        ncol=2 if self.robot.quivers else 3, fontsize=7, frameon=False,
                        mode="expand", borderaxespad=0.1, handlelength=1.6, columnspacing=0.8,
                        labelspacing=0.3)
        if not self.robot.quivers:
            return
        # the scale keys: a round force whose arrow fits in the corner (the arrows of
        # the largest forces are FORCE_ARROW_MAX long; how many pixels that is depends on
        # the view)
        x0, x1 = self.window[:2] if self.follow else self.ax.get_xlim()
        px_per_m = self.ax.get_window_extent().width / (x1 - x0)
        room_m = KEY_ROOM * self.fig.bbox.width / px_per_m
        what = {"traction": "traction (+ fwd)", "lateral": "lateral (+ left)"}
        for row, (kind, scale, q) in enumerate(self.robot.quivers):
            newtons = _round_down(min(FORCE_ARROW_MAX, room_m) / scale)
            self.ax.quiverkey(q, 0.80, height * (0.82 - 0.32 * row), newtons,
                              f"{what[kind]}  {newtons:g} N", coordinates="figure", labelpos="W",
                              fontproperties={"size": 7})
        rc = self.run.reactions
        peak_tr = force_peak(rc, ("F_trac1", "F_trac2"))
        peak_lat = force_peak(rc, ("F_lat1", "F_lat2"))
        self.fig.text(0.99, height * 0.1, f"ground on the wheels; largest: traction {peak_tr:.3g} N, "
                      f"lateral {peak_lat:.2g} N", ha="right", va="bottom", fontsize=6, color="0.35")

    def _road_strip(self, bottom: float, height: float) -> None:
        """The strip below the scene: the road profile h(s) [mm] and the robot's current s [m]."""
        tr = self.run.traj
        ax = self.fig.add_axes((0.1, bottom, 0.86, height))
        idx = self.path_idx
        s, h = tr["s"], tr["h"]
        ax.plot(s[idx], 1e3 * h[idx], color="0.35", lw=0.9)
        ax.set_ylabel("h [mm]", fontsize=7, labelpad=1)
        ax.set_xlabel("distance travelled s [m]", fontsize=7, labelpad=0)
        ax.tick_params(labelsize=7)
        ax.grid(True, alpha=0.35, lw=0.6)
        ax.autoscale_view()
        ax.margins(x=0.0, y=0.15)
        ax.set_autoscale_on(False)
        (marker,) = ax.plot([], [], "v", color=OUTLINE_EDGE, ms=6, zorder=3)
        vline = ax.axvline(float(s[0]), color=OUTLINE_EDGE, lw=0.8, alpha=0.6)
        label = ax.text(0.01, 0.85, "", transform=ax.transAxes, fontsize=7, va="top")
        self.road = (marker, vline, label)

    def show(self, i: int) -> None:
        """Set the artists to frame ``i``: the robot at sample ``i`` (with its forces), the
        path so far, the target point, the view when it follows the robot, the title (t [s],
        V [m/s], Omega [rad/s], U1/U2 [V]) and the road strip's marker."""
        tr = self.run.traj
        self.robot.place(i)
        j = int(np.searchsorted(self.path_idx, i, side="right"))
        xs = np.append(tr["x"][self.path_idx[:j]], tr["x"][i])
        ys = np.append(tr["y"][self.path_idx[:j]], tr["y"][i])
        self.trail.set_data(xs, ys)
        if self.target is not None:
            self.target.set_data([tr["x_ref"][i]], [tr["y_ref"][i]])
        if self.follow:
            x0, x1, y0, y1 = self.window
            cx, cy = float(tr["x"][i]), float(tr["y"][i])
            self.ax.set_xlim(cx + x0, cx + x1)
            self.ax.set_ylim(cy + y0, cy + y1)
        parts = [f"t = {float(tr['t'][i]):6.2f} s"]
        if "V" in tr:
            parts.append(f"V = {_signed(tr['V'][i])} m/s")
        if "Omega" in tr:
            parts.append(f"Omega = {_signed(tr['Omega'][i])} rad/s")
        if "U1" in tr and "U2" in tr:
            parts.append(f"U1/U2 = {float(tr['U1'][i]):.3g}/{float(tr['U2'][i]):.3g} V")
        self.title.set_text("  ".join(parts))
        if self.road is not None:
            marker, vline, label = self.road
            s, h = float(tr["s"][i]), float(tr["h"][i])
            marker.set_data([s], [1e3 * h])
            vline.set_xdata([s, s])
            text = f"h = {1e3 * h:+.1f} mm"
            if "z" in tr:
                text += f", z = {1e3 * float(tr['z'][i]):+.1f} mm"
            label.set_text(text)


def _round_down(value: float) -> float:
    """The largest 1, 2 or 5 times a power of ten that is <= ``value`` (> 0)."""
    exp = math.floor(math.log10(value))
    for mant in (5.0, 2.0, 1.0):
        if mant * 10.0**exp <= value * (1 + 1e-12):
            return float(f"{mant * 10.0**exp:.12g}")
    return float(f"{10.0**exp:.12g}")  # pragma: no cover - value < 10**exp cannot happen


def _signed(value: float, digits: int = 2) -> str:
    """``value`` with a sign and ``digits`` decimals, never "-0.00"."""
    return f"{round(float(value), digits) + 0.0:+.{digits}f}"


def ffmpeg_path() -> str | None:
    """The ffmpeg that MP4s are written with: matplotlib's (``rcParams['animation.ffmpeg_path']``,
    by default ``ffmpeg`` on the PATH) if it runs, else the one the ``imageio-ffmpeg`` package
    ships (the ``video`` extra), else None."""
    if FFMpegWriter.isAvailable():
        return str(rcParams["animation.ffmpeg_path"])
    try:
        import imageio_ffmpeg  # the video extra: an ffmpeg binary from PyPI
    except ImportError:
        return None
    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError:  # pragma: no cover - a broken install
        return None


def _check_format(fmt: str) -> str | None:
    """The ffmpeg to use (None for a GIF)."""
    if fmt not in FORMATS:
        raise AnimationError(f"--format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    if fmt != "mp4":
        return None
    path = ffmpeg_path()
    if path is None:
        raise AnimationError(
            "--format mp4 needs ffmpeg, which was not found (install it, or pip install "
            "imageio-ffmpeg, the video extra); --format gif needs nothing more"
        )
    return path


def write_animation(
    run: Run,
    path: str | os.PathLike[str] | None = None,
    *,
    fps: float = DEFAULT_FPS,
    duration: float | None = None,
    max_frames: int = DEFAULT_MAX_FRAMES,
    fmt: str = "gif",
    dpi: float = ANIMATION_DPI,
    figsize: tuple[float, float] = ANIMATION_FIGSIZE,
    progress: Callable[[int, int], None] | None = None,
) -> AnimationResult:
    """Draw a run as a video and write it atomically.

    Parameters
    ----------
    run : gaussopt.output.scene.Run
        From :func:`gaussopt.output.scene.load_run`.
    path : path, optional
        Output file; default ``run.folder / f"animation.{fmt}"``. Its suffix must be
        ``.gif`` or ``.mp4`` as ``fmt`` says.
    fps, duration, max_frames
        The frame schedule (see :func:`gaussopt.output.scene.frame_schedule`).
    fmt : {"gif", "mp4"}
        GIF through Pillow; MP4 through ffmpeg, when installed.
    dpi, figsize
        Frame resolution [dots per inch] and size [in].
    progress : callable, optional
        Called as ``progress(done, total)`` after each frame drawn.

    Raises
    ------
    AnimationError
        On an unknown format, MP4 without ffmpeg, a path whose suffix does not match, or a
        bad schedule.
    """
    t0 = time.perf_counter()
    ffmpeg = _check_format(fmt)
    out = Path(path) if path is not None else run.folder / f"animation.{fmt}"
    if out.suffix.lower() != f".{fmt}":
        raise AnimationError(f"{out}: expected a file name ending in .{fmt} for --format {fmt}")
    schedule = frame_schedule(run.t, fps=fps, duration=duration, max_frames=max_frames)
    if schedule.coarse:  # fewer samples than frames: draw in between (linear in t)
        run = resample_run(run, schedule.times)
        schedule = FrameSchedule(indices=np.arange(schedule.times.size), fps=schedule.fps,
                                 times=schedule.times)
    scene = _Scene(run, schedule.indices, figsize=figsize, dpi=dpi)
    scene.speed.set_text(f"playback {schedule.speedup(run.t):.2g}x real time, {schedule.fps:.3g} fps")
    if fmt == "gif":
        writer = PillowWriter(fps=schedule.fps)
    else:
        writer = FFMpegWriter(fps=schedule.fps, metadata={"title": f"gaussopt: {run.name}"})
    with atomic_path(out) as tmp, rc_context({"animation.ffmpeg_path": ffmpeg} if ffmpeg else {}):
        _write_frames(writer, scene, schedule.indices, tmp, dpi, progress)
    return AnimationResult(
        path=out,
        format=fmt,
        n_frames=schedule.n_frames,
        fps=schedule.fps,
        video_duration_s=schedule.video_duration,
        speedup=schedule.speedup(run.t),
        bytes=out.stat().st_size,
        wall_time_s=time.perf_counter() - t0,
    )


def _write_frames(writer, scene: _Scene, indices: np.ndarray, path: Path, dpi: float,
                  progress: Callable[[int, int], None] | None = None) -> None:
    """Grab one frame per index into ``writer`` (set up on ``path``) and finish the file;
    ``progress(done, total)`` after each frame.

    Not ``writer.saving()``: its ``finally`` finishes the file even when a frame raised (an
    interrupt), and a Pillow writer with no frame yet then raises IndexError instead of the
    interrupt. Here a failure only ends an ffmpeg process; the caller's temporary file,
    with whatever was written, is removed."""
    writer.setup(scene.fig, str(path), dpi=dpi)
    try:
        with rc_context({"savefig.bbox": None}):  # as saving() does: frames of one size
            for k, i in enumerate(indices):
                scene.show(int(i))
                writer.grab_frame()
                if progress is not None:
                    progress(k + 1, len(indices))
    except BaseException:
        if isinstance(writer, FFMpegWriter):  # do not leave ffmpeg running
            with contextlib.suppress(Exception):
                writer.finish()
        raise
    writer.finish()


def frame_figure(run: Run, i: int, *, dpi: float = ANIMATION_DPI,
                 figsize: tuple[float, float] = ANIMATION_FIGSIZE) -> Figure:
    """One video frame, at sample ``i`` of the run, as a figure (e.g. for a still)."""
    n = run.t.size
    i = int(i) % n if n else 0
    scene = _Scene(run, np.array([0, i, n - 1]), figsize=figsize, dpi=dpi)
    scene.show(i)
    return scene.fig


# ---- the static counterpart (Fig. 2b) ---------------------------------------------------


def snapshots_figure(run: Run, every: float = 0.5, *, figsize=(6.4, 4.8), dpi: float = 110) -> Figure:
    """The platform's outline (with wheels, casters and C1) drawn every ``every`` seconds
    along the path of A, coloured by time (the seed's Fig. 2b).

    Parameters
    ----------
    run : gaussopt.output.scene.Run
    every : float
        Time between snapshots [s], > 0. The first and last samples are always drawn.
    """
    if not (every > 0):
        raise AnimationError(f"every: expected a positive time, got {every!r}")
    tr = run.traj
    t = tr["t"]
    fig = Figure(figsize=figsize, dpi=dpi, layout="constrained")
    ax = fig.add_subplot()
    idx = _decimate(t.size)
    ax.plot(tr["x"][idx], tr["y"][idx], color="0.45", lw=1.0, zorder=1, label="path of A")
    times = np.arange(t[0], t[-1] + 1e-9, every)
    snaps = np.unique(np.clip(np.searchsorted(t, times), 0, t.size - 1))
    snaps = np.unique(np.append(snaps, t.size - 1))
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    span = float(t[-1] - t[0]) or 1.0
    for k, i in enumerate(snaps):
        color = cmap(float(t[i] - t[0]) / span)
        robot = _Robot(ax, run, labels=(k == len(snaps) - 1), forces=False, edge=color,
                       face=(*color[:3], 0.08), zorder=2 + 0.01 * k)
        robot.heading.set_visible(k == len(snaps) - 1)
        robot.place(int(i))
    g = run.geometry
    x0, x1, y0, y1 = _view_limits(run, snaps, 0.15 * g.length)
    ax.update_datalim([(x0, y0), (x1, y1)])
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    sm = ScalarMappable(norm=Normalize(float(t[0]), float(t[-1])), cmap=cmap)
    fig.colorbar(sm, ax=ax, label="t [s]", shrink=0.8)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{run.name}: the platform every {every:g} s")
    ax.grid(True, alpha=0.4)
    handles = [
        Line2D([], [], color="0.45", lw=1.0, label="path of A"),
        Line2D([], [], ls="", marker="o", ms=6, mfc=C1_COLOR, mec="k", label="C1"),
        Patch(facecolor=WHEEL_COLOR, label="wheels (1 right, 2 left)"),
    ]
    held = [tr[k][snaps] > 0.5 for k in ("stuck1", "stuck2") if k in tr]
    if any(h.any() for h in held):
        handles.append(Patch(facecolor=STUCK_COLOR, label="wheel held by friction"))
    ax.legend(handles=handles, loc="best", fontsize="small")
    return fig
