"""Targets for the voltage optimiser: a geometric path P(s) and a time law s(t).

Every target is a planar path ``P(s)`` (2,) [m] of the axle midpoint A, for a path
parameter ``s`` in [0, 1], and either

- a **fixed time law** ``s(t)`` over a given ``duration`` (``timing: fixed``): the target
  position at time t is ``P(s(t))``; or
- **free timing** (``timing: free``): the optimiser chooses the progress s(t) (a state of
  the transcription, ``s(0) = 0``, ``s(T) = 1``, ``ds/dt >= 0``) and the final time T.

The path is one CasADi SX Function (:attr:`Target.path`); the numeric references and the
symbolic tracking term of a free-timing transcription both call it, so the path is
written once. Its derivatives come from automatic differentiation.

Kinds (keys of the ``target`` section in a problem file, all lengths [m], times [s],
angles [rad]):

==============  ===========================================================================
kind            path P(s), s in [0, 1], before ``rotation`` and ``origin`` are applied
==============  ===========================================================================
line            ``(length s, 0)``
circle          starts at the origin heading along +x: centre ``(0, +-radius)`` (``left``
                / ``right``), ``turns`` full turns
figure_eight    the lemniscate of Gerono ``(A sin th, A sin th cos th)``, th = 2 pi s:
                starts at its crossing point heading at +45 deg; ``amplitude`` A
lane_change     ``(length s, offset S((length s - x0) / transition))``, S the C3
                smoothstep, the lateral move centred on the run
waypoints       a C2 cubic spline: through ``[[t, x, y], ...]`` in time (``timing: fixed``,
                clamped: at rest at both ends), or through ``[[x, y], ...]`` by chord
                length (``timing: free``, end slopes along the end chords)
==============  ===========================================================================

The time law of a shape (``timing: fixed``) is a constant rate of progress with optional
C3 ramps at the start and the end (``ramp_up``, ``ramp_down`` [s]): with ramps the target
starts or ends at rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..problem.specs import TargetSpec


FREE_SPEED_GUESS = 0.5
"""Nominal speed [m/s] that sets the first guess of the final time of a free-timing
target without a ``duration``: path length / this speed."""
FREE_RAMP_FRACTION = 0.25
"""Ramp fraction of the guessed time law of a free-timing target (start and stop)."""
_HEADING_EPS = 1e-9
"""|P'(s)| [m] below which the heading is taken from P''(s) (a path that starts at rest)."""


# ---- smooth steps ----------------------------------------------------------------------


def smoothstep(u):
    """The C3 smoothstep ``-20u^7 + 70u^6 - 84u^5 + 35u^4`` on [0, 1] (0 and 1 outside).
    Works on numpy arrays and CasADi expressions alike (clipping by min/max)."""
    if isinstance(u, (ca.SX, ca.MX, ca.DM)):
        u = ca.fmin(ca.fmax(u, 0), 1)
    else:
        u = np.clip(u, 0.0, 1.0)
    return u**4 * (35 + u * (-84 + u * (70 - 20 * u)))


def _smoothstep_derivs(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(integral from 0, value, first and second derivative) of :func:`smoothstep` on [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    integral = u**5 * (7 + u * (-14 + u * (10 - 2.5 * u)))
    value = u**4 * (35 + u * (-84 + u * (70 - 20 * u)))
    d1 = 140 * u**3 * (1 - u) ** 3
    d2 = 420 * u**2 * (1 - u) ** 2 * (1 - 2 * u)
    return integral, value, d1, d2


@dataclass(frozen=True)
class TimeLaw:
    """Progress s(t) in [0, 1] at a constant rate, with C3 ramps at the start and the end.

    ``ds/dt = c r(t)``, r rising from 0 to 1 over ``ramp_up`` by :func:`smoothstep`, 1 in
    the middle, falling to 0 over ``ramp_down``; c = 1 / (T - ramp_up/2 - ramp_down/2) so
    that s(T) = 1.
    """

    duration: float
    """T [s]."""
    ramp_up: float = 0.0
    """[s]"""
    ramp_down: float = 0.0
    """[s]"""

    @property
    def rate(self) -> float:
        """c [1/s], the progress rate between the ramps."""
        return 1.0 / (self.duration - 0.5 * self.ramp_up - 0.5 * self.ramp_down)

    def __call__(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(s, ds/dt, d2s/dt2, d3s/dt3) at the times ``t`` (n,) [s]."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        c, T, tu, td = self.rate, self.duration, self.ramp_up, self.ramp_down
        s = c * t
        sd = np.full_like(t, c)
        sdd = np.zeros_like(t)
        sddd = np.zeros_like(t)
        if tu > 0.0:
            up = t < tu
            I, v, d1, d2 = _smoothstep_derivs(t[up] / tu)
            s[up] = c * tu * I
            sd[up] = c * v
            sdd[up] = c * d1 / tu
            sddd[up] = c * d2 / tu**2
            s[~up] = c * (0.5 * tu + (t[~up] - tu))
        if td > 0.0:
            down = t > T - td
            I, v, d1, d2 = _smoothstep_derivs((T - t[down]) / td)
            s[down] = 1.0 - c * td * I
            sd[down] = c * v
            sdd[down] = -c * d1 / td
            sddd[down] = c * d2 / td**2
        return s, sd, sdd, sddd


# ---- cubic splines (numpy) -------------------------------------------------------------


def cubic_spline(knots: np.ndarray, values: np.ndarray, ends: str = "natural") -> np.ndarray:
    """Coefficients of the C2 interpolating cubic spline.

    Parameters
    ----------
    knots : (n,) strictly increasing
    values : (n,) or (n, m)
    ends : ``natural`` (zero second derivative at both ends), ``clamped`` (zero first
        derivative at both ends: the curve starts and ends at rest) or ``chord`` (the first
        derivative at each end is the slope of the end chord, so that a geometric path
        leaves its first waypoint towards the second).

    Returns
    -------
    (n - 1, 4, m) array: on segment k, ``sum_j coef[k, j] (s - knots[k])**j``.
    """
    x = np.asarray(knots, dtype=float)
    y = np.asarray(values, dtype=float)
    y = y[:, None] if y.ndim == 1 else y
    n = x.size
    h = np.diff(x)
    dy = np.diff(y, axis=0) / h[:, None]
    A = np.zeros((n, n))
    rhs = np.zeros((n, y.shape[1]))
    for i in range(1, n - 1):
        A[i, i - 1], A[i, i], A[i, i + 1] = h[i - 1], 2 * (h[i - 1] + h[i]), h[i]
        rhs[i] = 6 * (dy[i] - dy[i - 1])
    if ends in ("clamped", "chord"):
        d0, dn = (0.0 * dy[0], 0.0 * dy[-1]) if ends == "clamped" else (dy[0], dy[-1])
        A[0, 0], A[0, 1] = 2 * h[0], h[0]
        rhs[0] = 6 * (dy[0] - d0)
        A[-1, -2], A[-1, -1] = h[-1], 2 * h[-1]
        rhs[-1] = 6 * (dn - dy[-1])
    elif ends == "natural":
        A[0, 0] = A[-1, -1] = 1.0
    else:  # pragma: no cover - validated by the loader
        raise ValueError(f"unknown spline ends {ends!r}")
    m = np.linalg.solve(A, rhs)  # second derivatives at the knots
    coef = np.empty((n - 1, 4, y.shape[1]))
    coef[:, 0] = y[:-1]
    coef[:, 1] = dy - h[:, None] * (2 * m[:-1] + m[1:]) / 6
    coef[:, 2] = m[:-1] / 2
    coef[:, 3] = (m[1:] - m[:-1]) / (6 * h[:, None])
    return coef


def _piecewise_cubic(s, knots: np.ndarray, coef: np.ndarray):
    """The spline of :func:`cubic_spline` as a CasADi expression of the scalar ``s``
    (a chain of if_else over the segments; the end segments extend beyond the knots)."""
    out = None
    for k in range(coef.shape[0] - 1, -1, -1):
        u = s - knots[k]
        seg = ca.vertcat(*[
            coef[k, 0, d] + u * (coef[k, 1, d] + u * (coef[k, 2, d] + u * coef[k, 3, d]))
            for d in range(coef.shape[2])
        ])
        out = seg if out is None else ca.if_else(s < knots[k + 1], seg, out)
    return out


# ---- the target ------------------------------------------------------------------------


class Target:
    """The paths and time laws of a :class:`gaussopt.problem.specs.TargetSpec` (see the
    module docstring); the CasADi path Functions are made on first use."""

    def __init__(self, spec: TargetSpec):
        self.spec = spec
        self.kind = spec.kind
        self.params = spec.params
        """The kind's parameters (lengths [m], angles [rad]); for waypoints ``points`` (n
        rows of (x, y)) and, with fixed timing, ``times`` (n,), as tuples."""
        self.duration = spec.duration
        """T [s] of a fixed time law; for free timing the first guess, or None (then
        :data:`FREE_SPEED_GUESS` sets it)."""
        self.timing = spec.timing
        self.ramp_up, self.ramp_down = spec.ramp_up, spec.ramp_down
        self.origin, self.rotation = spec.origin, spec.rotation
        self.min_duration, self.max_duration = spec.min_duration, spec.max_duration
        self._cache: dict = {}

    # ---- geometry ----------------------------------------------------------------------
    def path_expr(self, s):
        """P(s) (2,) [m] as a CasADi expression of the scalar SX ``s``."""
        p = self.params
        if self.kind == "line":
            local = ca.vertcat(p["length"] * s, 0 * s)
        elif self.kind == "circle":
            th = 2 * math.pi * p["turns"] * s
            sign = 1.0 if p["direction"] == "left" else -1.0
            local = ca.vertcat(p["radius"] * ca.sin(th), sign * p["radius"] * (1 - ca.cos(th)))
        elif self.kind == "figure_eight":
            th = 2 * math.pi * p["turns"] * s
            local = ca.vertcat(p["amplitude"] * ca.sin(th), p["amplitude"] * ca.sin(th) * ca.cos(th))
        elif self.kind == "lane_change":
            x = p["length"] * s
            x0 = 0.5 * (p["length"] - p["transition"])
            local = ca.vertcat(x, p["offset"] * smoothstep((x - x0) / p["transition"]))
        elif self.kind == "waypoints":
            knots, coef = self._spline()
            return _piecewise_cubic(s, knots, coef)
        else:  # pragma: no cover - validated by the loader
            raise ValueError(self.kind)
        c, sn = math.cos(self.rotation), math.sin(self.rotation)
        R = ca.DM([[c, -sn], [sn, c]])
        return ca.mtimes(R, local) + ca.DM(self.origin)

    def _spline(self) -> tuple[np.ndarray, np.ndarray]:
        if "spline" not in self._cache:
            pts = np.asarray(self.params["points"], dtype=float)
            if self.timing == "fixed":
                t = np.asarray(self.params["times"], dtype=float)
                knots = t / t[-1]
                ends = "clamped"
            else:
                chord = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))))
                knots = chord / chord[-1]
                ends = "chord"
            self._cache["spline"] = (knots, cubic_spline(knots, pts, ends))
        return self._cache["spline"]

    @property
    def path(self) -> ca.Function:
        """SX Function ``s -> P (2,)`` [m]."""
        if "path" not in self._cache:
            s = ca.SX.sym("s")
            self._cache["path"] = ca.Function("path", [s], [self.path_expr(s)], ["s"], ["P"])
        return self._cache["path"]

    @property
    def geometry(self) -> ca.Function:
        """SX Function ``s -> (P, dP/ds, d2P/ds2, d3P/ds3)``, each (2,)."""
        if "geometry" not in self._cache:
            s = ca.SX.sym("s")
            P = self.path_expr(s)
            d1 = ca.jacobian(P, s)
            d2 = ca.jacobian(d1, s)
            d3 = ca.jacobian(d2, s)
            self._cache["geometry"] = ca.Function("geometry", [s], [P, d1, d2, d3])
        return self._cache["geometry"]

    def path_length(self, samples: int = 2001) -> float:
        """Length of the path [m] (polygon through ``samples`` points)."""
        P = self.sample_path(np.linspace(0.0, 1.0, samples))
        return float(np.sum(np.hypot(*np.diff(P, axis=0).T)))

    def sample_path(self, s: np.ndarray) -> np.ndarray:
        """P at the path parameters ``s`` (n,): (n, 2) [m]."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        return np.array(self.path.map(s.size)(s[None, :])).T

    # ---- time ----------------------------------------------------------------------------
    @property
    def free(self) -> bool:
        return self.timing == "free"

    def nominal_duration(self) -> float:
        """T [s]: the fixed duration, or the first guess of a free final time."""
        if self.duration is not None:
            return float(self.duration)
        return self.path_length() / FREE_SPEED_GUESS

    def time_law(self, duration: float | None = None) -> TimeLaw:
        """The fixed time law; for free timing the law of the first guess (rest to rest)."""
        T = self.nominal_duration() if duration is None else float(duration)
        if self.free:
            ramp = FREE_RAMP_FRACTION * T
            return TimeLaw(T, self.ramp_up or ramp, self.ramp_down or ramp)
        return TimeLaw(T, self.ramp_up, self.ramp_down)

    def duration_bounds(self) -> tuple[float, float]:
        """(min, max) of the final time [s] of a free-timing target."""
        T = self.nominal_duration()
        lo = self.min_duration if self.min_duration is not None else 0.05 * T
        hi = self.max_duration if self.max_duration is not None else 20.0 * T
        return lo, hi

    def position(self, t: np.ndarray, duration: float | None = None) -> np.ndarray:
        """Target position (n, 2) [m] at the times ``t`` (n,) [s] under the time law."""
        s = self.time_law(duration)(t)[0]
        return self.sample_path(s)

    def reference(self, t: np.ndarray, duration: float | None = None) -> dict[str, np.ndarray]:
        """The motion along the target at the times ``t`` (n,) [s]: a kinematic inverse.

        Returns ``x, y`` [m], ``psi`` [rad] (the path's tangent direction, unwrapped),
        ``V`` [m/s], ``Omega`` [rad/s], ``Vdot`` [m/s^2], ``Omegadot`` [rad/s^2] and ``s``
        (n,). Where the path stands still (dP/ds = 0, e.g. clamped waypoints at the ends)
        the heading comes from d2P/ds2 and the curvature is regularised.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        s, sd, sdd, sddd = self.time_law(duration)(t)
        G = self.geometry.map(t.size)(s[None, :])
        P, d1, d2, d3 = (np.array(g).T for g in G)
        # time derivatives of the position
        v = d1 * sd[:, None]
        a = d2 * sd[:, None] ** 2 + d1 * sdd[:, None]
        j = d3 * sd[:, None] ** 3 + 3 * d2 * (sd * sdd)[:, None] + d1 * sddd[:, None]
        # at rest at the start P' ~ s P''(0); at rest at the end P' ~ (s - 1) P''(1)
        toward = np.where(s < 0.5, 1.0, -1.0)[:, None] * d2
        tangent = np.where(np.hypot(*d1.T)[:, None] > _HEADING_EPS, d1, toward)
        psi = np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))
        speed = np.hypot(*v.T)
        v2 = np.maximum(speed**2, 1e-8)
        cross_va = v[:, 0] * a[:, 1] - v[:, 1] * a[:, 0]
        dot_va = np.sum(v * a, axis=1)
        Omega = cross_va / v2
        Vdot = dot_va / np.sqrt(v2)
        cross_vj = v[:, 0] * j[:, 1] - v[:, 1] * j[:, 0]
        Omegadot = cross_vj / v2 - 2 * cross_va * dot_va / v2**2
        return {"x": P[:, 0], "y": P[:, 1], "psi": psi, "V": speed, "Omega": Omega,
                "Vdot": Vdot, "Omegadot": Omegadot, "s": s}

    def start_heading(self) -> float:
        """The path's tangent direction at s = 0 [rad]."""
        return float(self.reference(np.array([0.0]))["psi"][0])

    def describe(self) -> dict[str, Any]:
        """A JSON-friendly description (:meth:`TargetSpec.describe`)."""
        return self.spec.describe()
