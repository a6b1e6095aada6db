"""The reduced dynamics integrated: prediction and linearisation (``gaussopt track``)."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from ..model.integrator import rk4
from .dynamics import ReducedDynamics


@dataclass(frozen=True)
class Flow:
    """The reduced dynamics :attr:`ReducedDynamics.f` integrated by classical RK4
    (:func:`gaussopt.model.integrator.rk4`) over a time h in ``steps`` equal substeps, with
    the voltages linear between ``steps + 1`` equally spaced nodes (the closed loop's ramped
    voltages, sampled at the substeps).

    Used by :mod:`gaussopt.control` to predict the state over a computation delay, to
    integrate the nominal trajectory of a plan, and to linearise the dynamics along it
    (the time-varying LQR).
    """

    steps: int
    """RK4 substeps."""
    step: ca.Function
    """(z (7,), U (2, steps + 1) [V], h [s], eps [rad/s]) -> z (7,) after h."""
    jacobian: ca.Function
    """(z, U, h, eps) -> (z after h (7,), d/dz (7, 7), d/dU (7, 2 (steps + 1))), the
    derivative by U column-major: column 2 j + k is the node j's voltage U_(k+1)."""


def build_flow(dyn: ReducedDynamics, steps: int) -> Flow:
    """:class:`Flow` of the reduced dynamics with ``steps`` RK4 substeps (eps stays an
    input, as in :attr:`ReducedDynamics.f`)."""
    if steps < 1:
        raise ValueError(f"steps: expected a positive integer, got {steps}")
    z0 = ca.SX.sym("z", 7)
    U = ca.SX.sym("U", 2, steps + 1)
    h = ca.SX.sym("h")
    eps = ca.SX.sym("eps")
    dt = h / steps
    z = z0

    def rates(parts, u):
        return (dyn.f(parts[0], u, eps),)

    for j in range(steps):
        ua, ub = U[:, j], U[:, j + 1]
        (z,) = rk4(rates, (z,), dt, (ua, 0.5 * (ua + ub), ub))
    step = ca.Function("flow", [z0, U, h, eps], [z], ["z", "U", "h", "eps"], ["z_end"])
    jac = ca.Function("flow_jacobian", [z0, U, h, eps],
                      [z, ca.jacobian(z, z0), ca.jacobian(z, ca.vec(U))],
                      ["z", "U", "h", "eps"], ["z_end", "dz", "dU"])
    return Flow(steps=steps, step=step, jacobian=jac)
