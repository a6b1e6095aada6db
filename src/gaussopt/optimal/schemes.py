"""Collocation schemes on the unit interval: Legendre, Radau and Hermite-Simpson.

A :class:`Scheme` holds the points of an interval and the matrices of the interpolating
polynomial through them (its derivative at the points, its end value, its integrals), which
the transcriptions of :mod:`gaussopt.optimal.transcription` and
:mod:`gaussopt.estimation.fit` use.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..problem.specs import SCHEMES


@dataclass(frozen=True)
class Scheme:
    """A collocation scheme on the unit interval.

    Each interval has ``npts = len(tau)`` points: the state at ``tau[j]`` is ``z_j``; the
    state polynomial interpolates them. For Legendre and Radau (degree d) the points are
    ``0`` and the d collocation points; for Hermite-Simpson they are ``0, 1/2, 1`` (the
    last is the next interval's start).
    """

    name: str
    degree: int
    tau: np.ndarray
    """(npts,) points in [0, 1]."""
    C: np.ndarray
    """(npts, npts) ``C[j, r] = dl_j/dtau (tau_r)``: the derivative of the interpolating
    polynomial at point r is ``sum_j C[j, r] z_j``."""
    D: np.ndarray
    """(npts,) ``l_j(1)``: the state at the end of the interval."""
    B: np.ndarray
    """(npts,) ``int_0^1 l_j``: the quadrature weights."""
    Lint: np.ndarray
    """(npts, npts) ``Lint[r, j] = int_0^tau_r l_j``: quadrature to each point."""
    order: int
    """Classical order of the state at the interval ends (non-stiff)."""

    @property
    def npts(self) -> int:
        return self.tau.size

    @property
    def interior(self) -> int:
        """Number of point states that are decision variables of the interval (all but the
        start, and for Hermite-Simpson all but the start and the end)."""
        return self.npts - 2 if self.name == "hermite_simpson" else self.npts - 1

    @property
    def collocated(self) -> tuple[int, ...]:
        """Indices of the points where the dynamics are evaluated."""
        return tuple(range(self.npts)) if self.name == "hermite_simpson" else tuple(range(1, self.npts))


def _lagrange(tau: np.ndarray):
    polys = []
    for j in range(tau.size):
        p = np.poly1d([1.0])
        for r in range(tau.size):
            if r != j:
                p *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        polys.append(p)
    return polys


def make_scheme(name: str, degree: int = 3) -> Scheme:
    """The scheme ``name`` (one of :data:`SCHEMES`) of the given degree (Legendre and
    Radau; Hermite-Simpson is cubic, its degree is 3)."""
    if name == "hermite_simpson":
        tau = np.array([0.0, 0.5, 1.0])
        order, degree = 4, 3
    elif name in ("legendre", "radau"):
        if not 1 <= degree <= 9:
            raise ValueError(f"degree: expected 1..9, got {degree}")
        tau = np.array([0.0, *ca.collocation_points(degree, name)])
        order = 2 * degree if name == "legendre" else 2 * degree - 1
    else:
        raise ValueError(f"scheme: expected one of {SCHEMES}, got {name!r}")
    polys = _lagrange(tau)
    n = tau.size
    C = np.array([[polys[j].deriv()(tau[r]) for r in range(n)] for j in range(n)])
    D = np.array([p(1.0) for p in polys])
    B = np.array([p.integ()(1.0) for p in polys])
    Lint = np.array([[polys[j].integ()(tau[r]) for j in range(n)] for r in range(n)])
    return Scheme(name=name, degree=degree, tau=tau, C=C, D=D, B=B, Lint=Lint, order=order)
