"""The reduced state and the map to the simulator's full state (eq. 4).

Under the rolling constraints (eq. 2) the robot's five velocities carry two independent
ones, the speed V of the axle's midpoint A and the yaw rate Omega. The reduced state

    z = (x, y, psi, V, Omega, i1, i2)   (7,)   [m, m, rad, m/s, rad/s, A, A]

with the wheel angles (phi1, phi2) [rad] gives the simulator's state (12,)

    (q, qdot, i) = (x, y, psi, phi1, phi2, V cos psi, V sin psi, Omega,
                    (V + l Omega) / r, (V - l Omega) / r, i1, i2)

(qdot = H(q) (V, Omega)). The functions here are the one definition of that map: they
take CasADi expressions (SX, MX, DM) and numpy arrays alike, a numpy z of shape (7, n)
giving a (12, n) state.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

REDUCED_STATE = ("x", "y", "psi", "V", "Omega", "i1", "i2")
"""The entries of the reduced state z."""

_CASADI = (ca.SX, ca.MX, ca.DM)


def _symbolic(*values) -> bool:
    return any(isinstance(v, _CASADI) for v in values)


def wheel_rates(V, Omega, l, r):
    """The wheel rates (phi1', phi2') = ((V + l Omega) / r, (V - l Omega) / r) [rad/s] of the
    speed V [m/s] and yaw rate Omega [rad/s] (eq. 2), with the half track l and the wheel
    radius r [m]."""
    return (V + l * Omega) / r, (V - l * Omega) / r


def full_state(z, phi, l, r, at_origin: bool = False):
    """The simulator's state (q, qdot, i) (12,) of a reduced state ``z`` (7, ...) and the
    wheel angles ``phi`` (2, ...) (eq. 4).

    Parameters
    ----------
    z : (>= 7,) or (>= 7, n)
        The reduced state (x, y, psi, V, Omega, i1, i2) [SI]; further entries are ignored.
    phi : (2,) or (2, n)
        The wheel angles [rad] (ignored with ``at_origin``).
    l, r : float or CasADi scalar
        The half track and the wheel radius [m].
    at_origin : bool
        Replace the pose by x = y = psi = phi1 = phi2 = 0 (the motion does not depend on
        where the robot stands or which way it faces).

    Returns
    -------
    A CasADi column (12,) if any input is a CasADi type, else a numpy array (12,) or
    (12, n).
    """
    symbolic = _symbolic(z, phi, l, r)
    V, Om = z[3], z[4]
    if at_origin:
        pose = [0, 0, 0, 0, 0]
        c, s = 1, 0
    else:
        pose = [z[0], z[1], z[2], phi[0], phi[1]]
        c, s = (ca.cos(z[2]), ca.sin(z[2])) if symbolic else (np.cos(z[2]), np.sin(z[2]))
    rates = wheel_rates(V, Om, l, r)
    parts = [*pose, V * c, V * s, Om, rates[0], rates[1], z[5], z[6]]
    if symbolic:
        return ca.vertcat(*parts)
    return np.stack(np.broadcast_arrays(*[np.asarray(v, dtype=float) for v in parts]))


def reduced_derivative(z, xdot, at_origin: bool = False) -> list:
    """The derivative of the reduced state (7 entries) from the full state's derivative
    ``xdot`` (12,) at the reduced state ``z``: the kinematics xdot = V cos psi,
    ydot = V sin psi, psidot = Omega, then Vdot = xddot cos psi + yddot sin psi (at the
    origin, xddot), Omegadot = psiddot and the currents' rates."""
    symbolic = _symbolic(z, xdot)
    cos, sin = (ca.cos, ca.sin) if symbolic else (np.cos, np.sin)
    psi = z[2]
    if at_origin:
        Vdot = xdot[5]
    else:
        Vdot = xdot[5] * cos(psi) + xdot[6] * sin(psi)
    return [z[3] * cos(psi), z[3] * sin(psi), z[4], Vdot, xdot[7], xdot[10], xdot[11]]
