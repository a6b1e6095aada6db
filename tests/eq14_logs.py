"""Measured logs made by an integrator independent of the project's simulator: eq. 14 of
the seed paper (the reduced dynamics in closed form, with m and J from the bodies by eq. 9,
NOTES.md), without rolling friction, integrated by ``scipy.integrate.solve_ivp`` (DOP853,
rtol = atol = 1e-11) piecewise between the voltage switches, sampled on the log's rows with
seeded Gaussian noise.

Import as ``from eq14_logs import eq14_log`` (pytest puts this folder on ``sys.path``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from gaussopt.estimation import MeasuredLog


@dataclass(frozen=True)
class Robot14:
    """The quantities of eq. 14 [SI]; the defaults are not the seed's robot."""

    m1: float = 42.0
    J1: float = 2.7
    a: float = 0.1
    b: float = 0.5
    l: float = 0.21
    r: float = 0.07
    mk: float = 1.1
    Jy: float = 0.004
    n: float = 16.0
    c: float = 0.045
    R: float = 0.8
    L: float = 0.004
    mu_n: float = 4.0
    mu_b: float = 0.7
    g: float = 9.81

    @property
    def m(self) -> float:
        return self.m1 + 2 * (self.Jy + self.mk * self.r**2) / self.r**2

    @property
    def J(self) -> float:
        return self.J1 + self.m1 * self.a**2 + 2 * (self.Jy + self.mk * self.r**2) * self.l**2 / self.r**2

    def rhs(self, t, y, U1, U2):
        """d/dt of (x, y, psi, V, Omega, i1, i2) by eq. 14."""
        _, _, psi, V, Om, i1, i2 = y
        n, c, r, l = self.n, self.c, self.r, self.l
        Vd = (n * c / r * (i1 + i2) - self.mu_n * V + self.m1 * self.a * Om**2) / self.m
        Od = (n * c * l / r * (i1 - i2) - self.mu_b * Om - self.m1 * self.a * V * Om) / self.J
        d1 = (U1 - self.R * i1 - n * c * (V + l * Om) / r) / self.L
        d2 = (U2 - self.R * i2 - n * c * (V - l * Om) / r) / self.L
        return [V * math.cos(psi), V * math.sin(psi), Om, Vd, Od, d1, d2]

    def problem_robot(self, **guesses) -> dict:
        """The ``robot`` section of a problem file for this robot (no rolling friction),
        with ``guesses`` (section paths such as ``motors.constant``) replacing values."""
        data = {
            "platform": {"mass": self.m1, "yaw_inertia": self.J1, "com_offset": self.a, "wheelbase": self.b},
            "wheels": {"half_track": self.l, "radius": self.r, "mass": self.mk, "spin_inertia": self.Jy,
                       "yaw_inertia": 0.0},
            "motors": {"gear_ratio": self.n, "constant": self.c, "resistance": self.R, "inductance": self.L},
            "resistance": {"linear": self.mu_n, "angular": self.mu_b},
            "rolling_friction": 0.0, "gravity": self.g,
        }
        for path, value in guesses.items():
            section, key = path.split(".")
            data[section][key] = value
        return data


def eq14_states(robot: Robot14, times, U1, U2, t: np.ndarray, y0=None) -> np.ndarray:
    """(7, len(t)) states of eq. 14 on ``t`` under the zero-order-hold schedule (times,
    U1, U2), from rest at the origin (or ``y0``)."""
    edges = [*times, float(t[-1])]
    y = np.zeros(7) if y0 is None else np.asarray(y0, dtype=float)
    out = np.full((7, t.size), np.nan)
    for k in range(len(times)):
        t0, t1 = edges[k], edges[k + 1]
        if t1 <= t0:
            continue
        sol = solve_ivp(robot.rhs, (t0, t1), y, method="DOP853", rtol=1e-11, atol=1e-11,
                        args=(U1[k], U2[k]), dense_output=True)
        assert sol.success, sol.message
        sel = (t >= t0) & (t <= t1)
        out[:, sel] = sol.sol(t[sel])
        y = sol.y[:, -1]
    assert np.all(np.isfinite(out))
    return out


NAMES = ("x", "y", "psi", "V", "Omega", "i1", "i2")


def eq14_log(robot: Robot14, times, U1, U2, duration: float, rate: float, noise: dict[str, float],
             seed: int = 0, outliers: dict[int, float] | None = None) -> MeasuredLog:
    """A log of eq. 14 sampled at ``rate`` [Hz] for ``duration`` [s] with seeded noise of
    the stds ``noise`` on its columns; ``outliers`` adds {row: offset [A]} to i1."""
    t = np.round(np.arange(0.0, duration + 0.5 / rate, 1.0 / rate), 12)
    Z = eq14_states(robot, times, U1, U2, t)
    rng = np.random.default_rng(seed)
    cols = {}
    for name, std in noise.items():
        cols[name] = Z[NAMES.index(name)] + std * rng.standard_normal(t.size)
    for row, offset in (outliers or {}).items():
        cols["i1"][row] += offset
    k = np.searchsorted(np.asarray(times), t, side="right") - 1
    U = np.column_stack([np.asarray(U1)[k], np.asarray(U2)[k]])
    return MeasuredLog("eq14.csv", t, U, cols)


def write_log(path, log: MeasuredLog):
    """Write ``log`` as a CSV file (full precision)."""
    cols = {"t": log.t, "U1": log.U[:, 0], "U2": log.U[:, 1], **log.columns}
    lines = [",".join(cols)] + [",".join(repr(float(v[k])) for v in cols.values()) for k in range(log.rows)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
