"""The reduced dynamics of the Gauss step QP, the dynamics that the collocation collocates.

The dynamics are :attr:`gaussopt.model.Model.accel`, the closed-form KKT solve of the
step QP, called symbolically at every collocation point; there is no second model.

Reduced state
-------------
The simulator's 12-state carries q, qdot and the currents, but under the rolling
constraints (eq. 2) only two velocities are independent. The transcription collocates
the reduced state

    z = (x, y, psi, V, Omega, i1, i2)   (7,)   [m, m, rad, m/s, rad/s, A, A]

(plus the path progress s for free timing) and maps it to the 12-state with
qdot = H(q) (V, Omega) (eq. 4) before calling ``accel``; it reads back
Vdot = xddot cos psi + yddot sin psi and Omegadot = psiddot. Why not the 12-state: its
five velocities carry only two independent ones, the rolling constraints A(q) qdot = 0
(eq. 2) fix the other three. The exact flow keeps them, a collocation polynomial does
not (A(q) is nonlinear in psi), so the collocated 12-state drifts off the constraint
manifold by the discretisation error, and imposing eq. 2 as extra equalities makes them
redundant with the invariance of the dynamics (a rank-deficient constraint Jacobian that
the linear solver must pivot around). The reduced state satisfies eq. 2 by construction,
has 7 instead of 12 collocated states per point and no redundant rows. The wheel angles
phi1, phi2 do not enter the dynamics and are recovered by quadrature.

Frame invariance. The motion of the robot does not depend on where it stands or which way
it faces: ``accel`` is evaluated at x = y = psi = 0 (and phi = 0) with the same (V, Omega,
i), which gives the same Vdot, Omegadot, di/dt as at the true pose (tested to rounding),
and the pose enters only through the kinematics xdot = V cos psi, ydot = V sin psi,
psidot = Omega. With the robot's parameters as constants the expression folds from about
1500 to about 370 operations, and its Hessian has no (psi, V) cross terms; the benchmark
measures about seven times less time per IPOPT iteration.

Rolling friction. ``accel`` takes the friction sign s_k as an input; the collocation passes
the smooth sign ``s_k = tanh(phi_k' / eps)`` (``eps`` [rad/s], default 1e-2) with all
wheels rolling (sigma = 0). The replay with the exact simulator (stick and breakaway)
measures what the smoothing costs.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..model.graph import Model
from ..model.state import REDUCED_STATE, full_state, reduced_derivative

STATE_NAMES = REDUCED_STATE
"""The reduced state (see the module docstring)."""
STATE_UNITS = ("m", "m", "rad", "m/s", "rad/s", "A", "A")
PROGRESS = "s"
"""The extra state of a free-timing transcription: the path parameter in [0, 1]."""


@dataclass(frozen=True)
class ReducedDynamics:
    """The dynamics of the reduced state, built from :attr:`Model.accel` (and
    :attr:`Model.kkt` for the lateral force) with the robot's parameters as constants."""

    f: ca.Function
    """(z (7,), U (2,), eps) -> zdot (7,) [SI]; eps [rad/s] is the width of the smooth
    friction sign tanh(phi'/eps)."""
    lateral: ca.Function
    """(z (7,), U (2,), eps) -> lam[8], the ground's total lateral force on the axle [N]."""
    power: ca.Function
    """(z (7,), U (2,), eps) -> U1 i1 + U2 i2 [W] (from :attr:`Model.power`)."""
    full_state: ca.Function
    """(z (7,), phi (2,)) -> x (12,): the simulator's state, qdot = H(q) (V, Omega)."""



def build_reduced_dynamics(model: Model, robot, at_origin: bool = True) -> ReducedDynamics:
    """Build :class:`ReducedDynamics` for one robot (its parameters become constants; the
    friction-sign width eps stays an input, so that one NLP serves a continuation in it)."""
    p = ca.DM(robot.vector())
    N = ca.DM(np.array(robot.static_loads()[:2]))
    l, r = robot.wheels.half_track, robot.wheels.radius
    z = ca.SX.sym("z", 7)
    U = ca.SX.sym("U", 2)
    phi = ca.SX.sym("phi", 2)
    eps = ca.SX.sym("eps")
    x12 = full_state(z, phi, l, r, at_origin)
    sigma = ca.DM.zeros(2)
    sgn = ca.tanh(x12[8:10] / eps)
    xd = model.accel(x12, U, p, N, sigma, sgn)
    zdot = ca.vertcat(*reduced_derivative(z, xd, at_origin))
    f = ca.Function("f_reduced", [z, U, eps], [zdot], ["z", "U", "eps"], ["zdot"])
    lam = model.kkt(x12, p, N, sigma, sgn)[1]
    lateral = ca.Function("lateral", [z, U, eps], [lam[8]], ["z", "U", "eps"], ["F_lat"])
    P = model.power(x12, U, p, N, sigma, sgn)
    power = ca.Function("power_el", [z, U, eps], [P[0]], ["z", "U", "eps"], ["P_el"])
    full = ca.Function("full_state", [z, phi], [full_state(z, phi, l, r)], ["z", "phi"], ["x"])
    return ReducedDynamics(f=f, lateral=lateral, power=power, full_state=full)
