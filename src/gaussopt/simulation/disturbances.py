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

from ..problem.robot import Robot, with_payload
from ..problem.specs import BumpsSpec, Disturbances, ISO8608_GD0, ISO8608_N0, Iso8608Spec, RoadSpec


@dataclass(frozen=True)
class Road:
    """A road profile under the robot (eq. 17): heights at the distance travelled, linear
    in between and constant beyond the ends."""

    s: np.ndarray
    """Distance travelled [m], strictly increasing (the robot starts at s = 0)."""
    h: np.ndarray
    """Road height [m] at each s."""


@dataclass(frozen=True)
class LoadChange:
    """A payload that lands on the platform at time t (Fig. 4b)."""

    time: float
    """t [s]."""
    robot: Robot
    """The robot with the payload on board (mass, centre of mass and inertia changed)."""
    mode: str = "continuous"
    """``continuous`` (velocities continuous) or ``drop`` (a plastic impact of a payload
    with no horizontal velocity: the generalized momentum along the motions the
    constraints allow is conserved)."""
    payload_mass: float = 0.0
    """[kg], for the report."""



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


