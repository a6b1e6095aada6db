"""Random disturbing forces: rough roads (eq. 17) and abrupt load changes (Fig. 4).

Every random quantity is drawn from a ``numpy.random.Generator`` seeded by the problem's
``seed`` (or the ensemble's), so the same seed gives the same numbers.

Roads are tables of the road height h [m] against the distance travelled s [m]; the
model interpolates linearly between the entries and keeps the end values beyond them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .params import Platform, Robot
from .simulate import LoadChange, Road

ISO8608_GD0 = {c: 16e-6 * 4**k for k, c in enumerate("ABCDEFGH")}
"""ISO 8608 road classes: the geometric mean of the displacement PSD Gd(n0) [m^3] at the
reference spatial frequency n0 = 0.1 cycles/m (class A 16e-6 ... class H 262144e-6)."""
ISO8608_N0 = 0.1
"""Reference spatial frequency [cycles/m]."""


@dataclass(frozen=True)
class BumpsSpec:
    """Bumps of random height and spacing (the paper's case): raised-cosine bumps
    h = A (1 - cos(2 pi (s - s0) / w)) / 2 over s0 <= s <= s0 + w."""

    amplitude_mean: float
    """[m]"""
    amplitude_std: float
    """[m]"""
    spacing_mean: float
    """Distance from one bump's start to the next [m]."""
    spacing_std: float
    """[m]"""
    width: float
    """Length of one bump [m]."""
    length: float = 100.0
    """Length of road generated [m]; beyond it the road is flat."""
    start: float | None = None
    """Start of the first bump [m] (default: one mean spacing)."""


@dataclass(frozen=True)
class TableSpec:
    s: tuple[float, ...]
    """Distance travelled [m], strictly increasing."""
    h: tuple[float, ...]
    """Road height [m]."""


@dataclass(frozen=True)
class Iso8608Spec:
    """A random profile with the displacement PSD Gd(n) = Gd(n0) (n / n0)^-2 of ISO 8608."""

    road_class: str
    """A ... H."""
    wavelength_min: float = 0.35
    """Shortest wavelength [m] (the standard's range is 0.35 ... 90 m: n up to 2.83 /m)."""
    wavelength_max: float = 90.0
    """Longest wavelength [m]."""
    length: float = 100.0
    """[m]"""
    step: float = 0.05
    """Spacing of the table [m]."""


@dataclass(frozen=True)
class RoadSpec:
    stiffness: float
    """Suspension stiffness (eq. 17's c) [N/m]."""
    damping: float
    """Suspension damping (eq. 17's alpha) [N s/m]."""
    profile: BumpsSpec | TableSpec | Iso8608Spec


@dataclass(frozen=True)
class PayloadSpec:
    mass: float
    """[kg]"""
    time: float
    """When it lands [s]."""
    position: tuple[float, float]
    """Where it lands, platform frame from A (x1 forward, y1 left) [m]."""
    mode: str = "continuous"
    """``continuous`` or ``drop``."""
    yaw_inertia: float = 0.0
    """The payload's own yaw inertia about its centre [kg m^2]."""


@dataclass(frozen=True)
class MovingPayloadSpec:
    """A payload that moves on the platform along a prescribed path: a body of the QP whose
    position in the platform frame is r(t) (a rheonomic constraint). The path goes from
    ``start_at`` to ``end_at`` and back, r(t) = r0 + (r1 - r0) (1 - cos(2 pi t / T)) / 2."""

    mass: float
    """[kg]"""
    start_at: tuple[float, float]
    """r0: platform frame from A (x1 forward, y1 left) [m]."""
    end_at: tuple[float, float]
    """r1 [m]"""
    period: float
    """T [s]"""
    yaw_inertia: float = 0.0
    """[kg m^2] about its centre."""

    def __call__(self, t: float) -> np.ndarray:
        """(r, r', r'') (6,) at time t [m, m/s, m/s^2]."""
        r0, r1 = np.asarray(self.start_at, dtype=float), np.asarray(self.end_at, dtype=float)
        w = 2.0 * np.pi / self.period
        d = r1 - r0
        return np.concatenate([
            r0 + d * 0.5 * (1.0 - np.cos(w * t)),
            d * 0.5 * w * np.sin(w * t),
            d * 0.5 * w * w * np.cos(w * t),
        ])


@dataclass(frozen=True)
class Disturbances:
    road: RoadSpec | None = None
    payload: PayloadSpec | None = None
    moving_payload: MovingPayloadSpec | None = None


def bumps_road(spec: BumpsSpec, rng: np.random.Generator) -> Road:
    """Raised-cosine bumps with heights ~ Normal(mean, std) and spacings ~ Normal(mean,
    std) (at least one bump width), sampled at a tenth of the width."""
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
    return Road(s=s, h=h)


def iso8608_road(spec: Iso8608Spec, rng: np.random.Generator) -> Road:
    """A profile of the ISO 8608 class as a sum of harmonics with random phases,
    h(s) = sum_i A_i cos(2 pi n_i s + phi_i). The band 1/wavelength_max ... 1/wavelength_min
    is cut into bins of width 1/length; each harmonic sits at its bin's centre and carries
    the PSD's integral over the bin, A_i^2 / 2 = int Gd(n) dn with Gd(n) = Gd(n0) (n/n0)^-2,
    so that the profile's variance is the standard's."""
    gd0 = ISO8608_GD0[spec.road_class]
    n_lo, n_hi = 1.0 / spec.wavelength_max, 1.0 / spec.wavelength_min
    bins = max(int(round((n_hi - n_lo) * spec.length)), 1)
    edges = np.linspace(n_lo, n_hi, bins + 1)
    n = 0.5 * (edges[:-1] + edges[1:])
    amp = np.sqrt(2.0 * gd0 * ISO8608_N0**2 * (1.0 / edges[:-1] - 1.0 / edges[1:]))
    phase = rng.uniform(0.0, 2.0 * np.pi, size=n.size)
    s = np.arange(0.0, spec.length + 0.5 * spec.step, spec.step)
    h = np.zeros_like(s)
    for k in range(0, n.size, 256):  # in blocks, to bound memory
        h += (amp[k : k + 256, None] * np.cos(2 * np.pi * n[k : k + 256, None] * s[None, :] + phase[k : k + 256, None])).sum(axis=0)
    return Road(s=s, h=h - h[0])  # the robot starts at h = 0


def make_road(spec: RoadSpec, rng: np.random.Generator) -> Road:
    prof = spec.profile
    if isinstance(prof, BumpsSpec):
        road = bumps_road(prof, rng)
    elif isinstance(prof, Iso8608Spec):
        road = iso8608_road(prof, rng)
    else:
        road = Road(s=np.asarray(prof.s, dtype=float), h=np.asarray(prof.h, dtype=float))
    return pad_road(road)


def pad_road(road: Road) -> Road:
    """Pad the table with its last value to a power-of-two size (minus the two far end
    points the model adds), so that roads of similar size share one compiled model."""
    n = len(road.s)
    size = 1 << max(int(math.ceil(math.log2(n + 2))), 3)
    extra = size - 2 - n
    if extra <= 0:
        return road
    s_end = road.s[-1]
    ds = max(road.s[-1] - road.s[-2], 1e-3) if n > 1 else 1.0
    s = np.concatenate([road.s, s_end + ds * np.arange(1, extra + 1)])
    h = np.concatenate([road.h, np.full(extra, road.h[-1])])
    return Road(s=s, h=h)


def with_payload(robot: Robot, spec: PayloadSpec) -> Robot:
    """The robot with the payload fixed on the platform: the platform's mass, centre of
    mass (a, e) and yaw inertia about the new centre of mass (parallel-axis theorem)."""
    p = robot.platform
    m = p.mass + spec.mass
    px, py = spec.position
    a = (p.mass * p.com_offset + spec.mass * px) / m
    e = (p.mass * p.com_lateral + spec.mass * py) / m
    J = (
        p.yaw_inertia + p.mass * ((p.com_offset - a) ** 2 + (p.com_lateral - e) ** 2)
        + spec.yaw_inertia + spec.mass * ((px - a) ** 2 + (py - e) ** 2)
    )
    return replace(robot, platform=replace(p, mass=m, com_offset=a, com_lateral=e, yaw_inertia=J))


def realise(dist: Disturbances | None, robot: Robot, seed: int | None):
    """Draw one realisation: (robot with the road's suspension, Road or None, LoadChange or
    None)."""
    if dist is None:
        return robot, None, None
    rng = np.random.default_rng(seed)
    road = None
    if dist.road is not None:
        robot = replace(robot, suspension_stiffness=dist.road.stiffness, suspension_damping=dist.road.damping)
        road = make_road(dist.road, rng)
    if dist.moving_payload is not None:
        mp = dist.moving_payload
        robot = replace(robot, moving_payload_mass=mp.mass, moving_payload_yaw_inertia=mp.yaw_inertia)
    change = None
    if dist.payload is not None:
        pl = dist.payload
        change = LoadChange(time=pl.time, robot=with_payload(robot, pl), mode=pl.mode, payload_mass=pl.mass)
    return robot, road, change


def check_platform(platform: Platform, half_track: float) -> str | None:
    """Why a platform (with payload) would tip, or None if it stands."""
    if not (0.0 <= platform.com_offset < platform.wheelbase):
        return f"the centre of mass lands at x1 = {platform.com_offset:.4g} m, outside [0, wheelbase)"
    if abs(platform.com_lateral) >= half_track:
        return f"the centre of mass lands at y1 = {platform.com_lateral:.4g} m, outside the track"
    return None
