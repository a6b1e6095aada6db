"""Constraint reactions from the step QP's multipliers (eq. 18-19), and the power budget.

Sign conventions (see the README's figure):

- The multipliers ``lam`` of :mod:`gaussopt.model` act on the bodies as the generalized
  constraint force ``G' lam`` (and ``Ef' lam_f`` for the stuck wheels).
- Joint rows of wheel k: ``lam[3k:3k+2]`` is the force [N] that the *platform exerts on
  wheel k* at the wheel centre (world frame), ``lam[3k+2]`` the yaw moment [N m] on it.
- Rolling rows: ``lam[6 + k]`` is the ground's traction force on wheel k [N], along the
  heading (positive forward); ``lam[8]`` the ground's total lateral force on the axle [N]
  (positive to the left, +y1), shared as ``w_k lam[8]`` with ``w_k = N_k / (N1 + N2)``.
- ``R12``, ``M12`` (eq. 19): the resultant force and moment that the *wheels exert on the
  platform*, reduced to A (moment about A, counter-clockwise positive).
- Platform-frame components carry the suffixes ``_x``, ``_y`` (x1 forward, y1 left);
  world-frame components ``_wx``, ``_wy``.
"""

from __future__ import annotations

import numpy as np

from .model import NB, NC

REACTION_COLUMNS = (
    "t", "Z", "Z_eq18", "Z_platform",
    "F_lat", "F_lat1", "F_lat2", "F_trac1", "F_trac2",
    "R12_x", "R12_y", "M12", "R12_wx", "R12_wy",
    "Rw1_x", "Rw1_y", "Mw1", "Rw2_x", "Rw2_y", "Mw2",
    "Fg1_wx", "Fg1_wy", "Fg2_wx", "Fg2_wy",
    "N1", "N2", "N_casters", "M_fr1", "M_fr2", "stuck1", "stuck2",
    "P_el1", "P_el2", "P_cu1", "P_cu2", "P_road", "P_fric", "P_constraint",
    "E_el", "E_cu", "E_road", "E_fric", "E_kin", "E_mag",
)
"""Columns of ``reactions.csv`` (units in :data:`REACTION_UNITS`)."""

REACTION_UNITS = {
    "t": "s", "Z": "N^2/kg", "Z_eq18": "N^2/kg", "Z_platform": "N^2/kg",
    "F_lat": "N", "F_lat1": "N", "F_lat2": "N", "F_trac1": "N", "F_trac2": "N",
    "R12_x": "N", "R12_y": "N", "M12": "N m", "R12_wx": "N", "R12_wy": "N",
    "Rw1_x": "N", "Rw1_y": "N", "Mw1": "N m", "Rw2_x": "N", "Rw2_y": "N", "Mw2": "N m",
    "Fg1_wx": "N", "Fg1_wy": "N", "Fg2_wx": "N", "Fg2_wy": "N",
    "N1": "N", "N2": "N", "N_casters": "N", "M_fr1": "N m", "M_fr2": "N m",
    "stuck1": "-", "stuck2": "-",
    "P_el1": "W", "P_el2": "W", "P_cu1": "W", "P_cu2": "W", "P_road": "W", "P_fric": "W",
    "P_constraint": "W",
    "E_el": "J", "E_cu": "J", "E_road": "J", "E_fric": "J", "E_kin": "J", "E_mag": "J",
}


def _cross(a_x, a_y, b_x, b_y):
    return a_x * b_y - a_y * b_x


def reaction_columns(sim, result) -> dict[str, np.ndarray]:
    """Reactions, loads and powers at every row of a simulation.

    Parameters
    ----------
    sim : gaussopt.simulate.Simulator
        The simulator that produced ``result`` (its model, parameters and loads).
    result : gaussopt.simulate.SimulationResult

    Returns
    -------
    dict of (n,) arrays, keyed by :data:`REACTION_COLUMNS`.
    """
    model, p, Nw = sim.model, sim.p, sim.N
    n = len(result.t)
    X = result.x.T
    sigma = result.stuck.T.astype(float)
    s = result.sign.T
    P = np.tile(p[:, None], (1, n))
    N = np.tile(Nw[:, None], (1, n))
    kkt = model.kkt.map(n)
    Xdd, lam, lam_f, Z, F = (np.array(v) for v in kkt(X, P, N, sigma, s))
    _, _, G, _, Ef, _ = (np.array(v) for v in _qp_map(model, n)(X, P, N, sigma, s))
    _, Xdot = (np.array(v) for v in model.kinematics.map(n)(X[:5], X[5:10], P))
    U = result.U.T
    powers = np.array(model.power.map(n)(X, U, P, N, sigma, s))
    energies = np.array(model.energy.map(n)(X, P))

    rob = sim.robot
    l, delta = rob.wheels.half_track, rob.rolling_friction
    psi = result.x[:, 2]
    c, sn = np.cos(psi), np.sin(psi)

    def to_platform(fx, fy):
        return c * fx + sn * fy, -sn * fx + c * fy

    # platform -> wheel joint forces (world) and yaw moments
    f1x, f1y, tau1 = lam[0], lam[1], lam[2]
    f2x, f2y, tau2 = lam[3], lam[4], lam[5]
    R12_wx, R12_wy = -(f1x + f2x), -(f1y + f2y)
    # moments about A of the wheels' forces on the platform, applied at A + y_k e_y
    ey_x, ey_y = -sn, c
    M12 = (
        _cross(-l * ey_x, -l * ey_y, -f1x, -f1y)
        + _cross(l * ey_x, l * ey_y, -f2x, -f2y)
        - tau1 - tau2
    )
    R12_x, R12_y = to_platform(R12_wx, R12_wy)
    Rw1_x, Rw1_y = to_platform(f1x, f1y)
    Rw2_x, Rw2_y = to_platform(f2x, f2y)

    F_trac1, F_trac2, F_lat = lam[6], lam[7], lam[8]
    w1, w2 = Nw[0] / Nw.sum(), Nw[1] / Nw.sum()
    F_lat1, F_lat2 = w1 * F_lat, w2 * F_lat

    # friction moments (eq. 16): applied for a rolling wheel, the multiplier when stuck
    M_fr = np.where(sigma > 0, lam_f, -delta * N * s)

    # the total constraint force on each body coordinate and eq. 18
    R = _gen_force(G, lam, n) + _gen_force(Ef, lam_f, n)
    mass = np.array([p[0], p[0], p[1], p[6], p[6], p[8], p[7], p[6], p[6], p[8], p[7]])
    pos = mass > 0
    Z_eq18 = 0.5 * np.sum(R[pos] ** 2 / mass[pos, None], axis=0)
    Z_platform = 0.5 * np.sum(R[:3] ** 2 / mass[:3, None], axis=0)
    P_constraint = np.sum(R * Xdot, axis=0)

    cur = result.x[:, 10:12]
    Rm = rob.motors.resistance
    _, N_c = rob.static_loads()[1:]
    return {
        "t": result.t, "Z": Z.ravel(), "Z_eq18": Z_eq18, "Z_platform": Z_platform,
        "F_lat": F_lat, "F_lat1": F_lat1, "F_lat2": F_lat2, "F_trac1": F_trac1, "F_trac2": F_trac2,
        "R12_x": R12_x, "R12_y": R12_y, "M12": M12, "R12_wx": R12_wx, "R12_wy": R12_wy,
        "Rw1_x": Rw1_x, "Rw1_y": Rw1_y, "Mw1": tau1, "Rw2_x": Rw2_x, "Rw2_y": Rw2_y, "Mw2": tau2,
        "Fg1_wx": c * F_trac1 - sn * F_lat1, "Fg1_wy": sn * F_trac1 + c * F_lat1,
        "Fg2_wx": c * F_trac2 - sn * F_lat2, "Fg2_wy": sn * F_trac2 + c * F_lat2,
        "N1": N[0], "N2": N[1], "N_casters": np.full(n, N_c),
        "M_fr1": M_fr[0], "M_fr2": M_fr[1],
        "stuck1": result.stuck[:, 0].astype(int), "stuck2": result.stuck[:, 1].astype(int),
        "P_el1": result.U[:, 0] * cur[:, 0], "P_el2": result.U[:, 1] * cur[:, 1],
        "P_cu1": Rm * cur[:, 0] ** 2, "P_cu2": Rm * cur[:, 1] ** 2,
        "P_road": powers[2], "P_fric": powers[3], "P_constraint": P_constraint,
        "E_el": result.energy[:, 0], "E_cu": result.energy[:, 1],
        "E_road": result.energy[:, 2], "E_fric": result.energy[:, 3],
        "E_kin": energies[0], "E_mag": energies[1],
    }


def _gen_force(G, lam, n):
    """G' lam per row: G is (rows, NB*n) from a mapped Function (blocks side by side)."""
    rows = G.shape[0]
    Gb = G.reshape(rows, n, NB).transpose(0, 2, 1)  # (rows, NB, n)
    return np.einsum("rbn,rn->bn", Gb, lam)


_QP_MAPS: dict = {}


def _qp_map(model, n):
    key = (id(model), n)
    if key not in _QP_MAPS:
        _QP_MAPS.clear()
        _QP_MAPS[key] = model.qp.map(n)
    return _QP_MAPS[key]


def energy_balance(columns: dict[str, np.ndarray]) -> dict[str, float]:
    """Energy balance over a run [J]: electrical energy in against copper loss, road and
    friction dissipation and the change of kinetic and magnetic energy."""
    E_in = float(columns["E_el"][-1])
    out = {
        "electrical_in": E_in,
        "copper_loss": float(columns["E_cu"][-1]),
        "road_resistance": float(columns["E_road"][-1]),
        "rolling_friction": float(columns["E_fric"][-1]),
        "kinetic_change": float(columns["E_kin"][-1] - columns["E_kin"][0]),
        "magnetic_change": float(columns["E_mag"][-1] - columns["E_mag"][0]),
    }
    spent = sum(v for k, v in out.items() if k != "electrical_in")
    out["residual"] = E_in - spent
    out["relative_residual"] = abs(E_in - spent) / max(abs(E_in), 1e-300)
    return out
