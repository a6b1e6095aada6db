"""What an animation of a run shows, without drawing it: the run folder read back, the
platform's outline and parts in the plane, the frame schedule, and the force scale.

This module is pure numpy. The drawing (matplotlib) is in :mod:`gaussopt.output.animation`,
which turns a :class:`Run` into a GIF or MP4, and into the static snapshot figure.

Frames and signs follow the README ("Conventions" and the ``reactions.csv`` diagram):

* world frame O x y, z up; platform frame A x1 y1 with A the midpoint of the driving axle,
  x1 forward along the heading psi (counter-clockwise from the world x axis), y1 to the left;
* C1, the platform's centre of mass, at x1 = a; the massless front casters at
  (x1, y1) = (b, -l) and (b, +l);
* wheel 1 at y1 = -l (the right-hand wheel, spin rate (V + l Omega)/r), wheel 2 at
  y1 = +l (left);
* ``F_trac_k`` [N]: the ground's force on wheel k along +x1 (forward); ``F_lat_k`` [N]: the
  ground's lateral force on wheel k along +y1 (to the left).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..problem.files import load_problem
from ..problem.schema import ProblemError
from ..problem.specs import PayloadSpec as Payload  # a load put on the platform
from .tables import read_table_file, table_path

__all__ = [
    "AnimationError",
    "FORCE_ARROW_MAX",
    "FrameSchedule",
    "Geometry",
    "Payload",
    "Run",
    "force_peak",
    "force_scale",
    "frame_schedule",
    "load_run",
    "make_run",
    "platform_parts",
    "resample_run",
    "to_world",
]

FORCE_ARROW_MAX = 0.5
"""Length [m] of the arrow of the largest wheel force over the run."""

NEGLIGIBLE_FORCE = 1e-6
"""Relative size below which a kind of force counts as zero for its scale."""

DEFAULT_FPS = 20.0
"""Frames per second of the video."""
DEFAULT_MAX_FRAMES = 200
"""Most frames in a video: a 60 s run then plays in 10 s at 20 fps (6x speed)."""

RUN_FOLDER = "a folder written by `gaussopt simulate --out` or `gaussopt optimize --out`"
"""What :func:`load_run` reads, for its messages."""

TRAJECTORY_NEEDS = ("t", "x", "y", "psi")
FORCE_COLUMNS = ("F_trac1", "F_trac2", "F_lat1", "F_lat2")


class AnimationError(ValueError):
    """A run folder cannot be animated: the message names the file and what is missing."""


@dataclass(frozen=True)
class Geometry:
    """The plan-view dimensions of the robot [m], from the problem's ``robot`` mapping."""

    a: float
    """A to C1 along x1 (``robot.platform.com_offset``) [m]."""
    b: float
    """A to the casters' axle along x1 (``robot.platform.wheelbase``) [m]."""
    l: float  # noqa: E741 - the seed's symbol
    """Half track (``robot.wheels.half_track``) [m]."""
    r: float
    """Wheel radius (``robot.wheels.radius``) [m]."""

    @classmethod
    def from_problem(cls, problem: Mapping[str, Any], where: str = "problem") -> Geometry:
        """Read a, b, l, r from a raw problem mapping (as in ``summary.json["problem"]``).

        Raises
        ------
        AnimationError
            If a key is missing or not a positive number (a may be 0).
        """
        keys = {
            "a": ("platform", "com_offset"),
            "b": ("platform", "wheelbase"),
            "l": ("wheels", "half_track"),
            "r": ("wheels", "radius"),
        }
        values: dict[str, float] = {}
        for sym, (group, key) in keys.items():
            node: Any = problem.get("robot") if isinstance(problem, Mapping) else None
            node = node.get(group) if isinstance(node, Mapping) else None
            value = node.get(key) if isinstance(node, Mapping) else None
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
            if not ok or value < 0 or (value == 0 and sym != "a"):
                raise AnimationError(
                    f"{where}: robot.{group}.{key}: expected a positive number, got {value!r}"
                )
            values[sym] = float(value)
        return cls(**values)

    @property
    def length(self) -> float:
        """Length of the drawn outline along x1 [m]."""
        rear, front = self.outline_x
        return front - rear

    @property
    def outline_x(self) -> tuple[float, float]:
        """x1 of the outline's rear and front edges [m]: a bit behind the axle (beyond the
        wheels), a bit beyond the casters."""
        return -1.5 * self.r, self.b + self.caster_radius + 0.5 * self.r

    @property
    def outline_half_width(self) -> float:
        """Half the outline's width [m]: the wheels (at y1 = -+l) lie just inside it."""
        return self.l + 0.45 * self.r

    @property
    def wheel_width(self) -> float:
        """Drawn width of a driving wheel [m]."""
        return 0.5 * self.r

    @property
    def caster_radius(self) -> float:
        """Drawn radius of a caster [m]."""
        return 0.4 * self.r


@dataclass(frozen=True)
class Run:
    """A run folder read back for drawing.

    ``traj`` holds the columns of ``trajectory.csv`` (each (nt,)), ``reactions`` those of
    ``reactions.csv`` (same rows) or None when the file is absent. ``road`` is true when
    the trajectory carries the road columns ``s`` [m] (distance travelled) and ``h`` [m]
    (road height under the robot), and maybe ``z`` [m] (body heave, eq. 17).
    """

    name: str
    folder: Path
    traj: dict[str, np.ndarray]
    geometry: Geometry
    reactions: dict[str, np.ndarray] | None = None
    payloads: tuple[Payload, ...] = ()
    notes: tuple[str, ...] = field(default=())
    """What was left out and why (e.g. a reactions file whose rows do not match)."""

    @property
    def t(self) -> np.ndarray:
        """The times of the rows [s], shape ``(nt,)``."""
        return self.traj["t"]

    @property
    def road(self) -> bool:
        """Whether the run has road columns (``s``, ``h``)."""
        return "s" in self.traj and "h" in self.traj

    @property
    def forces(self) -> bool:
        """Whether the run has its reactions (the force arrows)."""
        return self.reactions is not None

    @property
    def target(self) -> bool:
        """True when the trajectory carries an optimisation's reference path ``x_ref``,
        ``y_ref`` [m] (the output of ``gaussopt optimize``)."""
        return "x_ref" in self.traj and "y_ref" in self.traj


def _payloads(problem: Mapping[str, Any]) -> tuple[Payload, ...]:
    """Payloads from ``disturbances.payload`` (a mapping, or a list of them); entries that
    do not read as a payload are skipped (the problem loader is the one that validates)."""
    dist = problem.get("disturbances") if isinstance(problem, Mapping) else None
    node = dist.get("payload") if isinstance(dist, Mapping) else None
    if node is None:
        return ()
    items = node if isinstance(node, list) else [node]
    out = []
    for item in items:
        if not isinstance(item, Mapping):
            continue
        try:
            pos = item.get("position", (0.0, 0.0))
            out.append(
                Payload(
                    mass=float(item.get("mass", 0.0)),
                    time=float(item.get("time", 0.0)),
                    position=(float(pos[0]), float(pos[1])),
                    mode=str(item.get("mode", "continuous")),
                )
            )
        except (TypeError, ValueError, IndexError, KeyError):
            continue
    return tuple(out)


def load_run(folder: str | os.PathLike[str]) -> Run:
    """Read a run folder written by ``gaussopt simulate --out FOLDER``.

    Needs ``trajectory.csv`` (at least ``t, x, y, psi``) and ``summary.json`` (its
    ``problem`` mapping gives the geometry). ``reactions.csv`` is optional: with it the
    wheel forces are drawn.

    Raises
    ------
    AnimationError
        On a missing folder or file, or a file that does not read as expected; the message
        is one line naming the file.
    """
    folder = Path(folder)
    summary_path = folder / "summary.json"
    if not folder.is_dir():
        raise AnimationError(f"{folder}: no such run folder (expected {RUN_FOLDER})")
    traj_path = table_path(folder, "trajectory")
    if traj_path is None:
        if (folder / "ensemble.json").is_file():
            raise AnimationError(
                f"{folder}: an ensemble folder has no single trajectory to animate (run one realisation "
                f"with `gaussopt simulate PROBLEM --seed S --out DIR` and animate that)")
        raise AnimationError(f"{folder / 'trajectory.csv'}: no such file (expected {RUN_FOLDER})")
    try:
        traj = read_table_file(traj_path)
    except (ValueError, KeyError, OSError) as exc:
        raise AnimationError(f"{traj_path}: cannot read it: {_one_line(exc)}") from None
    missing = [k for k in TRAJECTORY_NEEDS if k not in traj]
    if missing:
        raise AnimationError(f"{traj_path}: missing columns {missing}")
    if traj["t"].size == 0:
        raise AnimationError(f"{traj_path}: no rows")
    if not summary_path.is_file():
        raise AnimationError(f"{summary_path}: no such file (it holds the robot's geometry)")
    try:
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    except (ValueError, OSError) as exc:
        raise AnimationError(f"{summary_path}: cannot read it: {_one_line(exc)}") from None
    problem = summary.get("problem") if isinstance(summary, dict) else None
    if not isinstance(problem, Mapping):
        problem = _problem_from_source(summary, summary_path)
    geometry = Geometry.from_problem(problem, f"{summary_path}: problem")

    notes: list[str] = []
    reactions = None
    reac_path = table_path(folder, "reactions")
    if reac_path is not None:
        try:
            reac = read_table_file(reac_path)
        except (ValueError, KeyError, OSError) as exc:
            raise AnimationError(f"{reac_path}: cannot read it: {_one_line(exc)}") from None
        absent = [k for k in FORCE_COLUMNS if k not in reac]
        if absent:
            notes.append(f"{reac_path.name}: no columns {absent}: forces not drawn")
        elif reac[FORCE_COLUMNS[0]].shape != traj["t"].shape:
            notes.append(
                f"{reac_path.name} has {reac[FORCE_COLUMNS[0]].size} rows, "
                f"{traj_path.name} {traj['t'].size}: forces not drawn"
            )
        else:
            reactions = reac
    name = summary.get("name") if isinstance(summary, dict) else None
    return Run(
        name=str(name or folder.name),
        folder=folder,
        traj=traj,
        geometry=geometry,
        reactions=reactions,
        payloads=_payloads(problem),
        notes=tuple(notes),
    )


def make_run(
    name: str,
    traj: Mapping[str, Any],
    problem: Mapping[str, Any],
    reactions: Mapping[str, Any] | None = None,
    folder: str | os.PathLike[str] = ".",
) -> Run:
    """A :class:`Run` from columns in memory (e.g. ``SimulationResult.columns()`` and the
    result's reactions, the columns of ``reactions.csv``) and the raw problem mapping
    (``Problem.raw``), without a run folder.

    Raises
    ------
    AnimationError
        If the columns ``t, x, y, psi`` or the geometry are missing.
    """
    cols = {k: np.asarray(v, dtype=float) for k, v in traj.items()}
    missing = [k for k in TRAJECTORY_NEEDS if k not in cols]
    if missing:
        raise AnimationError(f"{name}: missing trajectory columns {missing}")
    reac = None
    if reactions is not None:
        reac = {k: np.asarray(v, dtype=float) for k, v in reactions.items()}
    return Run(
        name=name,
        folder=Path(folder),
        traj=cols,
        geometry=Geometry.from_problem(problem, f"{name}: problem"),
        reactions=reac,
        payloads=_payloads(problem),
    )


def _problem_from_source(summary: Any, summary_path: Path) -> Mapping[str, Any]:
    """The raw problem mapping from the problem file a summary names in ``source`` (the
    summaries of ``gaussopt optimize`` carry no ``problem`` mapping)."""
    source = summary.get("source") if isinstance(summary, dict) else None
    if not isinstance(source, str) or not Path(source).is_file():
        raise AnimationError(
            f"{summary_path}: expected a `problem` mapping or the `source` problem file, "
            f"got neither (source = {source!r})"
        )
    try:
        return load_problem(source).raw
    except ProblemError as exc:
        raise AnimationError(f"{summary_path}: source: {_one_line(exc)}") from None


def _one_line(exc: BaseException) -> str:
    """The message of ``exc`` on one line."""
    return " ".join(str(exc).split())


# ---- geometry ---------------------------------------------------------------------------


def _rectangle(x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    """Corners (4, 2) of an axis-aligned rectangle, counter-clockwise from (x0, y0)."""
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def platform_parts(geom: Geometry) -> dict[str, np.ndarray]:
    """The robot's parts in the platform frame (x1 forward, y1 left, origin A) [m].

    Returns
    -------
    dict
        ``outline`` (4, 2): the platform's rectangle; ``wheel1``, ``wheel2`` (4, 2): the
        driving wheels, length 2r along x1, centred at (0, -l) and (0, +l);
        ``casters`` (2, 2): the casters' centres (b, -l), (b, +l); ``C1`` (2,): (a, 0);
        ``A`` (2,): (0, 0); ``label1``, ``label2`` (2,): where the wheel numbers go,
        just outside the outline beside each wheel; ``heading`` (2, 2): tail and tip of
        the heading arrow, ahead of the outline's front edge.
    """
    a, b, l, r = geom.a, geom.b, geom.l, geom.r
    rear, front = geom.outline_x
    hw, ww = geom.outline_half_width, geom.wheel_width
    label_y = hw + 0.9 * r
    return {
        "outline": _rectangle(rear, front, -hw, hw),
        "wheel1": _rectangle(-r, r, -l - ww / 2, -l + ww / 2),
        "wheel2": _rectangle(-r, r, l - ww / 2, l + ww / 2),
        "casters": np.array([[b, -l], [b, l]], dtype=float),
        "C1": np.array([a, 0.0]),
        "A": np.array([0.0, 0.0]),
        "label1": np.array([0.0, -label_y]),
        "label2": np.array([0.0, label_y]),
        "heading": np.array([[front, 0.0], [front + 0.45 * b, 0.0]]),
    }


def to_world(local: np.ndarray, x: float, y: float, psi: float) -> np.ndarray:
    """Platform-frame points (..., 2) to the world frame, for A at (x, y), heading psi."""
    local = np.asarray(local, dtype=float)
    c, s = math.cos(psi), math.sin(psi)
    wx = x + c * local[..., 0] - s * local[..., 1]
    wy = y + s * local[..., 0] + c * local[..., 1]
    return np.stack([wx, wy], axis=-1)


def force_scale(reactions: Mapping[str, np.ndarray] | None, kind: str = "all",
                length: float = FORCE_ARROW_MAX) -> float:
    """Arrow length per newton [m/N], so that the largest force of its kind over the run is
    drawn ``length`` long.

    Parameters
    ----------
    reactions : mapping or None
        The columns of ``reactions.csv``.
    kind : {"traction", "lateral", "all"}
        Scale by the largest |F_trac_k|, by the largest |F_lat_k|, or by the largest of
        both. The animation gives each kind its own scale (the lateral forces of a turn
        are typically an order of magnitude below the traction peak at start-up). A kind
        whose peak is below :data:`NEGLIGIBLE_FORCE` times the largest force of both kinds
        (rounding noise, such as the lateral force of a straight run) gets the scale of
        both, so that the noise is not blown up to a full-length arrow.
    length : float
        [m].

    Returns
    -------
    float
        0 when there are no forces of that kind (or all are zero).
    """
    if reactions is None:
        return 0.0
    keys = {"traction": FORCE_COLUMNS[:2], "lateral": FORCE_COLUMNS[2:], "all": FORCE_COLUMNS}
    if kind not in keys:
        raise ValueError(f"force_scale: kind: expected traction, lateral or all, got {kind!r}")
    peak, overall = force_peak(reactions, keys[kind]), force_peak(reactions, FORCE_COLUMNS)
    if peak <= NEGLIGIBLE_FORCE * overall:  # rounding noise (a straight run's lateral force)
        peak = overall
    return length / peak if peak > 0.0 else 0.0


def force_peak(reactions: Mapping[str, np.ndarray], keys=FORCE_COLUMNS) -> float:
    """The largest finite |value| [N] of the named columns over the run (0 if none)."""
    peak = 0.0
    for key in keys:
        v = np.asarray(reactions[key], dtype=float)
        v = v[np.isfinite(v)]
        if v.size:
            peak = max(peak, float(np.abs(v).max()))
    return peak


# ---- frames -----------------------------------------------------------------------------


@dataclass(frozen=True)
class FrameSchedule:
    """Which samples become frames, and how fast they play."""

    indices: np.ndarray
    """Sample (row) index of each frame, strictly increasing, shape (n_frames,)."""
    fps: float
    """Frames per second of the video (lower than asked when ``--duration`` and
    ``--max-frames`` both bind)."""
    times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """The evenly spaced frame times wanted [s], shape (n_wanted,). When the run has fewer
    samples than that, ``indices`` is shorter; :func:`resample_run` onto these times
    gives one sample per frame."""

    @property
    def coarse(self) -> bool:
        """True when the run has fewer samples than the frames wanted."""
        return self.n_frames < self.times.size

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.indices.size)

    @property
    def video_duration(self) -> float:
        """Length of the video [s]."""
        return self.n_frames / self.fps

    def speedup(self, t: np.ndarray) -> float:
        """Simulated seconds per second of video."""
        span = float(t[self.indices[-1]] - t[self.indices[0]]) if self.n_frames > 1 else 0.0
        return span / self.video_duration if self.video_duration > 0 else 0.0


def frame_schedule(
    t: np.ndarray,
    fps: float = DEFAULT_FPS,
    duration: float | None = None,
    max_frames: int = DEFAULT_MAX_FRAMES,
) -> FrameSchedule:
    """Pick the frames of a video of a run sampled at times ``t``.

    Without ``duration`` the run plays in real time (``(t[-1] - t[0]) * fps`` frames), or
    faster when that would exceed ``max_frames`` (then ``max_frames`` frames at ``fps``).
    With ``duration`` [s of video] the video has ``duration * fps`` frames; if that exceeds
    ``max_frames``, it keeps the duration with ``max_frames`` frames at a lower fps.
    The frame times are evenly spaced from ``t[0]`` to ``t[-1]``; each takes the nearest
    sample, and a sample is used once: a run with fewer rows than frames gives fewer
    indices (see :attr:`FrameSchedule.coarse` and :func:`resample_run`).

    Parameters
    ----------
    t : (nt,) array
        Sample times [s], non-decreasing.
    fps : float
        Frames per second, > 0.
    duration : float, optional
        Length of the video [s], > 0.
    max_frames : int
        Most frames, >= 1.
    """
    t = np.asarray(t, dtype=float)
    if not (fps > 0 and math.isfinite(fps)):
        raise AnimationError(f"fps: expected a positive number, got {fps!r}")
    if int(max_frames) < 1:
        raise AnimationError(f"max_frames: expected at least 1, got {max_frames!r}")
    if duration is not None and not (duration > 0 and math.isfinite(duration)):
        raise AnimationError(f"duration: expected a positive number of seconds, got {duration!r}")
    if t.size == 0:
        raise AnimationError("no samples to animate")
    span = float(t[-1] - t[0])
    video = span if duration is None else float(duration)
    n = max(1, int(round(video * fps)))
    if n > max_frames:
        n = int(max_frames)
        if duration is not None:
            fps = n / float(duration)
    times = np.linspace(t[0], t[-1], n) if n > 1 else t[:1]
    idx = np.searchsorted(t, times)
    idx = np.clip(idx, 0, t.size - 1)
    left = np.clip(idx - 1, 0, t.size - 1)
    take_left = np.abs(t[left] - times) <= np.abs(t[idx] - times)
    idx = np.unique(np.where(take_left, left, idx))
    return FrameSchedule(indices=idx.astype(int), fps=float(fps), times=times)


HELD_COLUMNS = ("U1", "U2", "stuck1", "stuck2")
"""Columns that hold from their sample's time until the next (step-post), so resampling
takes the previous sample's value rather than interpolating."""


def resample_run(run: Run, times: np.ndarray) -> Run:
    """The run at other times: every column interpolated linearly in t (the heading psi is
    continuous, not wrapped, so this is fine for drawing), :data:`HELD_COLUMNS` held from
    the previous sample. For drawing a coarsely sampled run (e.g. the collocation grid of
    an optimisation) at the frame rate; the physics is not re-evaluated.

    Parameters
    ----------
    run : Run
    times : (n,) array
        New sample times [s], increasing, within the run's time span.
    """
    t = run.t
    times = np.asarray(times, dtype=float)

    def resample(cols: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The columns at ``times``: interpolated, or held (:data:`HELD_COLUMNS`)."""
        out = {}
        prev = np.clip(np.searchsorted(t, times, side="right") - 1, 0, t.size - 1)
        for key, v in cols.items():
            v = np.asarray(v, dtype=float)
            out[key] = v[prev] if key in HELD_COLUMNS else np.interp(times, t, v)
        out["t"] = times.copy()
        return out

    return Run(
        name=run.name, folder=run.folder, traj=resample(run.traj), geometry=run.geometry,
        reactions=None if run.reactions is None else resample(run.reactions),
        payloads=run.payloads, notes=run.notes,
    )
