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

from ..model.calls import BufferedFunction
from ..model.compiled import compiled_by_source
from ..problem.robot import PARAM_NAMES, static_loads

REACTION_COLUMNS = (
    "t", "Z", "Z_eq18", "Z_platform",
    "F_lat", "F_lat1", "F_lat2", "F_trac1", "F_trac2",
    "R12_x", "R12_y", "M12", "R12_wx", "R12_wy",
    "Rw1_x", "Rw1_y", "Mw1", "Rw2_x", "Rw2_y", "Mw2",
    "Fg1_wx", "Fg1_wy", "Fg2_wx", "Fg2_wy",
    "N1", "N2", "N_casters", "M_fr1", "M_fr2", "stuck1", "stuck2",
    "P_el1", "P_el2", "P_cu1", "P_cu2", "P_road", "P_fric", "P_slip", "P_constraint",
    "E_el", "E_cu", "E_road", "E_fric", "E_slip", "E_kin", "E_mag",
)
"""Columns of ``reactions.csv`` (units in :data:`REACTION_UNITS`)."""

PAYLOAD_COLUMNS = ("RP_x", "RP_y", "MP", "P_drive", "E_drive")
"""Columns added with a moving payload: the platform's force (platform frame) and moment on
it, and the power and work of the drive that moves it along its path."""

REACTION_UNITS = {
    "RP_x": "N", "RP_y": "N", "MP": "N m", "P_drive": "W", "E_drive": "J",
    "t": "s", "Z": "N^2/kg", "Z_eq18": "N^2/kg", "Z_platform": "N^2/kg",
    "F_lat": "N", "F_lat1": "N", "F_lat2": "N", "F_trac1": "N", "F_trac2": "N",
    "R12_x": "N", "R12_y": "N", "M12": "N m", "R12_wx": "N", "R12_wy": "N",
    "Rw1_x": "N", "Rw1_y": "N", "Mw1": "N m", "Rw2_x": "N", "Rw2_y": "N", "Mw2": "N m",
    "Fg1_wx": "N", "Fg1_wy": "N", "Fg2_wx": "N", "Fg2_wy": "N",
    "N1": "N", "N2": "N", "N_casters": "N", "M_fr1": "N m", "M_fr2": "N m",
    "stuck1": "-", "stuck2": "-",
    "P_el1": "W", "P_el2": "W", "P_cu1": "W", "P_cu2": "W", "P_road": "W", "P_fric": "W",
    "P_slip": "W", "P_constraint": "W",
    "E_el": "J", "E_cu": "J", "E_road": "J", "E_fric": "J", "E_slip": "J", "E_kin": "J", "E_mag": "J",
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
    kind = sim.kind
    n = len(result.t)
    RP = np.zeros((n, 6)) if result.rp is None else result.rp
    # the road: the flat table (one for all rows), or the piece under each row's s
    road = [sim.grid, sim.heights] if sim.road is None else [sim.road.pieces_at(result.xr[:, 2])]
    cols = (
        result.x, result.xr, result.U, result.params, *road,
        result.stuck.astype(float), result.sign,
        result.slip.astype(float), result.slip_sign, RP,
    )
    N, lam, lam_f, Z, R, Xdot, powers, energies = _report_rows(sim, cols)
    P = result.params.T
    sigma = result.stuck.T.astype(float)
    s = result.sign.T
    slip = result.slip.T.astype(float)
    vs = result.slip_sign.T

    l = P[PARAM_NAMES.index("l")]
    delta = P[PARAM_NAMES.index("delta")]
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

    # contact forces: the multipliers of the rolling rows; a sliding contact (wheel slip)
    # has no row, and the ground's force on it is the Coulomb force against its slip
    mu = P[PARAM_NAMES.index("mu")]
    cbound = mu * np.vstack([N[0], N[1], N[0] + N[1]])
    contact = np.where(slip > 0, -cbound * vs, lam[6:9])
    F_trac1, F_trac2, F_lat = contact[0], contact[1], contact[2]
    n1s, n2s, _ = static_loads(P)
    w1, w2 = n1s / (n1s + n2s), n2s / (n1s + n2s)  # the split rule of the lateral row
    F_lat1, F_lat2 = w1 * F_lat, w2 * F_lat

    # friction moments (eq. 16): applied for a rolling wheel, the multiplier when stuck
    M_fr = np.where(sigma > 0, lam_f, -delta * N * s)

    # the total constraint force on each body coordinate and eq. 18
    im = {k: PARAM_NAMES.index(k) for k in ("m1", "J1", "mk", "Jz", "Jy", "mp", "Jp")}
    order = ["m1", "m1", "J1", "mk", "mk", "Jz", "Jy", "mk", "mk", "Jz", "Jy"]
    if kind.payload:
        order += ["mp", "mp", "Jp"]
    mass = P[[im[k] for k in order]]  # (nb, n): the mass of each body coordinate
    pos = mass > 0
    Z_eq18 = 0.5 * np.sum(np.where(pos, R**2 / np.where(pos, mass, 1.0), 0.0), axis=0)
    Z_platform = 0.5 * np.sum(R[:3] ** 2 / mass[:3], axis=0)
    P_constraint = np.sum(R * Xdot, axis=0)

    cur = result.x[:, 10:12]
    Rm = P[PARAM_NAMES.index("R")]
    N_c = static_loads(P)[2]
    # the casters' share follows the suspension force like the wheels'
    N_c = N_c * (N[0] + N[1]) / (static_loads(P)[0] + static_loads(P)[1])
    out = {
        "t": result.t, "Z": Z.ravel(), "Z_eq18": Z_eq18, "Z_platform": Z_platform,
        "F_lat": F_lat, "F_lat1": F_lat1, "F_lat2": F_lat2, "F_trac1": F_trac1, "F_trac2": F_trac2,
        "R12_x": R12_x, "R12_y": R12_y, "M12": M12, "R12_wx": R12_wx, "R12_wy": R12_wy,
        "Rw1_x": Rw1_x, "Rw1_y": Rw1_y, "Mw1": tau1, "Rw2_x": Rw2_x, "Rw2_y": Rw2_y, "Mw2": tau2,
        "Fg1_wx": c * F_trac1 - sn * F_lat1, "Fg1_wy": sn * F_trac1 + c * F_lat1,
        "Fg2_wx": c * F_trac2 - sn * F_lat2, "Fg2_wy": sn * F_trac2 + c * F_lat2,
        "N1": N[0], "N2": N[1], "N_casters": N_c,
        "M_fr1": M_fr[0], "M_fr2": M_fr[1],
        "stuck1": result.stuck[:, 0].astype(int), "stuck2": result.stuck[:, 1].astype(int),
        "P_el1": result.U[:, 0] * cur[:, 0], "P_el2": result.U[:, 1] * cur[:, 1],
        "P_cu1": Rm * cur[:, 0] ** 2, "P_cu2": Rm * cur[:, 1] ** 2,
        "P_road": powers[2], "P_fric": powers[3], "P_slip": powers[4], "P_constraint": P_constraint,
        "E_el": result.energy[:, 0], "E_cu": result.energy[:, 1],
        "E_road": result.energy[:, 2], "E_fric": result.energy[:, 3], "E_slip": result.energy[:, 4],
        "E_kin": energies[0], "E_mag": energies[1],
    }
    if kind.payload:
        # the platform's force on the moving payload (platform frame) and its power
        fpx, fpy = to_platform(lam[9], lam[10])
        out.update({"RP_x": fpx, "RP_y": fpy, "MP": lam[11], "P_drive": powers[5],
                    "E_drive": result.energy[:, 5]})
    # no negative zeros in the output (they are equal to 0, but read oddly)
    return {k: (v + 0.0 if np.asarray(v).dtype.kind == "f" else v) for k, v in out.items()}


REPORT_BLOCK = 1024
"""Rows per call of the compiled report Function."""
DRIFT_BLOCK = 1024
"""Rows per call of the compiled constraint residual (:func:`residual_rows`)."""
_REPORT_LIBS: dict = {}


def _report_library(sim) -> dict:
    """The compiled maps of a simulator's model kind, made once per process and cached on
    disk by the kind and the source that builds them (a warm cache loads them without
    building the model): ``report_rows`` (:attr:`gaussopt.model.Model.report_row` over
    :data:`REPORT_BLOCK` rows, the flat model's road table shared by the rows) and
    ``drift_rows`` (:attr:`gaussopt.model.Model.constraint_residual` over
    :data:`DRIFT_BLOCK` rows), called through their buffers (the DM conversions of
    ``__call__`` took 80 % of the time: :mod:`gaussopt.model.calls`)."""
    kind = sim.kind
    if kind not in _REPORT_LIBS:
        def build():
            model = sim.model
            names = model.report_row.name_in()
            shared = [names.index("grid"), names.index("heights")] if "grid" in names else []
            fmap = model.report_row.map("report_rows", "serial", REPORT_BLOCK, shared, [])
            drift = model.constraint_residual.map("drift_rows", "serial", DRIFT_BLOCK, [], [])
            # the row Functions go in too: the maps' code calls them by name
            return [model.report_row, fmap, model.constraint_residual, drift]

        text = f"report rows v2: kind {kind}, map {REPORT_BLOCK}, grid shared; drift rows v1: map {DRIFT_BLOCK}"
        lib = compiled_by_source(f"gaussopt_report{kind.tag}", text, ["report_rows", "drift_rows"], build)
        names = lib["report_rows"].name_in()
        shared = [names.index("grid"), names.index("heights")] if "grid" in names else []
        _REPORT_LIBS[kind] = {"report_rows": (BufferedFunction(lib["report_rows"]), shared),
                              "drift_rows": BufferedFunction(lib["drift_rows"])}
    return _REPORT_LIBS[kind]


def _report_rows(sim, cols):
    """Evaluate :attr:`gaussopt.model.Model.report_row` at every row, in compiled blocks.

    ``cols``: the row-wise inputs (n, k) in the Function's order, but the flat model's road
    table (grid, heights), which is one vector for all rows (a road model takes the road
    piece under each row, (n, PIECE), a row-wise input: the report's size does not depend on
    the road's). Returns its outputs as (k, n) arrays."""
    f, shared = _report_library(sim)["report_rows"]
    n = cols[0].shape[0]
    parts = []
    for a in range(0, n, REPORT_BLOCK):
        b = min(a + REPORT_BLOCK, n)
        block = []
        for i, c in enumerate(cols):
            if i in shared:  # the road table: one column for all the rows
                block.append(np.asarray(c))
                continue
            cb = c[a:b]
            if b - a < REPORT_BLOCK:  # pad with the last row
                cb = np.vstack([cb, np.repeat(cb[-1:], REPORT_BLOCK - (b - a), axis=0)])
            block.append(cb.T)
        parts.append([o[:, : b - a] for o in f(*block)])
    return [np.concatenate([p[k] for p in parts], axis=1) for k in range(len(parts[0]))]


def residual_rows(sim, X: np.ndarray, P: np.ndarray) -> np.ndarray:
    """A(q) qdot (eq. 2) at every row: states X (n, 12), parameters P (n, NP) -> (3, n)
    [m/s] (:attr:`gaussopt.model.Model.constraint_residual`, compiled over blocks of
    :data:`DRIFT_BLOCK` rows, the last padded with its last row)."""
    f = _report_library(sim)["drift_rows"]
    n = len(X)
    out = np.empty((3, n))
    for a in range(0, n, DRIFT_BLOCK):
        b = min(a + DRIFT_BLOCK, n)
        xb, pb = X[a:b], P[a:b]
        if b - a < DRIFT_BLOCK:
            pad = DRIFT_BLOCK - (b - a)
            xb = np.vstack([xb, np.repeat(xb[-1:], pad, axis=0)])
            pb = np.vstack([pb, np.repeat(pb[-1:], pad, axis=0)])
        out[:, a:b] = f(xb.T, pb.T)[0][:, : b - a]
    return out


def energy_balance(columns: dict[str, np.ndarray], load_change: float = 0.0) -> dict[str, float]:
    """Energy balance over a run [J]: electrical energy in against copper loss, road,
    rolling-friction and slip dissipation and the change of kinetic and magnetic energy.

    ``load_change`` is the kinetic energy that a load change added at once (negative for
    the plastic impact of a dropped payload), which the stored energies include but no
    power accounts for."""
    E_in = float(columns["E_el"][-1])
    out = {
        "electrical_in": E_in,
        "copper_loss": float(columns["E_cu"][-1]),
        "road_resistance": float(columns["E_road"][-1]),
        "rolling_friction": float(columns["E_fric"][-1]),
        "slip_friction": float(columns["E_slip"][-1]) if "E_slip" in columns else 0.0,
        "kinetic_change": float(columns["E_kin"][-1] - columns["E_kin"][0]),
        "magnetic_change": float(columns["E_mag"][-1] - columns["E_mag"][0]),
        "load_change": float(load_change),
        "payload_drive": float(columns["E_drive"][-1]) if "E_drive" in columns else 0.0,
    }
    spent = (
        out["copper_loss"] + out["road_resistance"] + out["rolling_friction"] + out["slip_friction"]
        + out["kinetic_change"] + out["magnetic_change"] - out["load_change"]
    )
    E_in = E_in + out["payload_drive"]  # the payload's drive does work too
    out["residual"] = E_in - spent
    out["relative_residual"] = abs(E_in - spent) / max(abs(E_in), 1e-300)
    return out
