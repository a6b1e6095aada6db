"""Constraint reactions from the step QP's multipliers (eq. 18-19), and the power budget:
the one place that turns the row vectors of a run (:func:`gaussopt.model.loop.row_layout`:
the multipliers, loads, constraint forces, powers and energies at each row) into the named
columns of ``reactions.csv``, for single runs, ensembles and tracked runs alike.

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

from ..model.cache import process_cache
from ..model.calls import BufferedFunction
from ..model.compiled import compiled_by_source
from ..model.cache import get_model
from ..model.graph import ModelKind
from ..model.loop import row_layout, row_size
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

ROAD_REACTION_COLUMNS = ("F_susp",)
"""Columns added on a road: the suspension force on the body (eq. 17) [N], as
:func:`ensemble_columns` gives it."""

PAYLOAD_COLUMNS = ("RP_x", "RP_y", "MP", "P_drive", "E_drive")
"""Columns added with a moving payload: the platform's force (platform frame) and moment on
it, and the power and work of the drive that moves it along its path."""

REACTION_UNITS = {
    "F_susp": "N", "RP_x": "N", "RP_y": "N", "MP": "N m", "P_drive": "W", "E_drive": "J",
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


ENSEMBLE_COLUMNS = ("F_lat", "R12", "M12", "N1", "N2", "N_casters", "F_susp")
"""What an ensemble keeps of the reactions at every row (:func:`ensemble_columns`): the
columns of :data:`REACTION_COLUMNS` and :data:`ROAD_REACTION_COLUMNS` of those names and
``R12 = hypot(R12_x, R12_y)``."""


def row_vectors(sim, result) -> np.ndarray:
    """The row vectors of the reactions (:func:`gaussopt.model.loop.row_layout`) at every
    row of ``result``, (n, row_size): those the simulation kept (the compiled loop's, from
    each step's own multipliers, and the event path's), or, for states that did not come
    from a simulation (a collocation grid, a log: ``result.quantities`` is None), the KKT
    solve at each row (:meth:`gaussopt.simulation.simulator.Simulator.row_vector`)."""
    if result.quantities is not None:
        return result.quantities
    n = len(result.t)
    held = np.concatenate([result.stuck.astype(float), 1.0 - result.slip.astype(float)], axis=1)
    sign = np.concatenate([result.sign, result.slip_sign], axis=1)
    rp = result.rp
    out = np.empty((n, row_size(sim.kind.payload)))
    for j in range(n):
        out[j] = sim.row_vector(result.x[j], result.xr[j], result.U[j], (held[j], sign[j]), float(result.t[j]),
                                result.params[j], np.zeros(6) if rp is None else rp[j])
    return out


def _payload(sim, rows: np.ndarray) -> bool:
    """Whether the rows are of a model with a moving payload (from ``sim``'s kind, or from
    their width when ``sim`` is None)."""
    if sim is None:
        return rows.shape[1] == row_size(True)
    return (sim if isinstance(sim, ModelKind) else sim.kind).payload


def _road(sim) -> bool:
    """Whether ``sim`` (a simulator, a model kind or None) is of a model with a road."""
    if sim is None:
        return False
    return (sim if isinstance(sim, ModelKind) else sim.kind).has_road


def _fields(rows: np.ndarray, payload: bool, names: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    """The row vectors (n, row_size) as their fields (k, n) (:func:`row_layout`): all, or
    those named."""
    layout = row_layout(payload)
    if names is not None:  # each field's rows contiguous, the others not copied
        return {k: np.ascontiguousarray(rows[:, layout[k]].T) for k in names}
    T = np.array(rows.T, order="C")  # (row_size, n), a copy: each field's rows contiguous
    return {k: T[sl] for k, sl in layout.items()}


def _to_platform(c, sn, fx, fy):
    return c * fx + sn * fy, -sn * fx + c * fy


def _cross(a_x, a_y, b_x, b_y):
    return a_x * b_y - a_y * b_x


def _resultant_force(lam):
    """R12 in the world frame (eq. 19): the wheels' forces on the platform."""
    return -(lam[0] + lam[3]), -(lam[1] + lam[4])


def _resultant_moment(lam, c, sn, l):
    """M12 (eq. 19): the moment about A of the wheels' forces on the platform, applied at
    A + y_k e_y, and their yaw moments."""
    ey_x, ey_y = -sn, c
    return (
        _cross(-l * ey_x, -l * ey_y, -lam[0], -lam[1])
        + _cross(l * ey_x, l * ey_y, -lam[3], -lam[4])
        - lam[2] - lam[5]
    )


def _lateral(result, N, lam, mu):
    """F_lat: the lateral row's multiplier, or (a sliding lateral contact) the Coulomb force
    against its slip (the third row of :func:`_contact_columns`' contact forces)."""
    return np.where(result.slip[:, 2] > 0, -(mu * (N[0] + N[1])) * result.slip_sign[:, 2], lam[8])


def _joint_columns(lam, c, sn, l) -> dict[str, np.ndarray]:
    """The platform's joint forces on the wheels and their resultant on the platform
    (eq. 19) from the joint rows' multipliers (``c, sn``: cos and sin of the heading)."""
    f1x, f1y, tau1 = lam[0], lam[1], lam[2]
    f2x, f2y, tau2 = lam[3], lam[4], lam[5]
    R12_wx, R12_wy = _resultant_force(lam)
    M12 = _resultant_moment(lam, c, sn, l)
    R12_x, R12_y = _to_platform(c, sn, R12_wx, R12_wy)
    Rw1_x, Rw1_y = _to_platform(c, sn, f1x, f1y)
    Rw2_x, Rw2_y = _to_platform(c, sn, f2x, f2y)
    return {"R12_x": R12_x, "R12_y": R12_y, "M12": M12, "R12_wx": R12_wx, "R12_wy": R12_wy,
            "Rw1_x": Rw1_x, "Rw1_y": Rw1_y, "Mw1": tau1, "Rw2_x": Rw2_x, "Rw2_y": Rw2_y, "Mw2": tau2}


def _contact_columns(result, N, lam, P, c, sn, loads) -> dict[str, np.ndarray]:
    """The ground's forces on the wheels: the multipliers of the rolling rows; a sliding
    contact (wheel slip) has no row, and the ground's force on it is the Coulomb force
    against its slip (``loads``: :func:`gaussopt.problem.robot.static_loads` of P)."""
    mu = P[PARAM_NAMES.index("mu")]
    cbound = mu * np.vstack([N[0], N[1], N[0] + N[1]])
    contact = np.where(result.slip.T > 0, -cbound * result.slip_sign.T, lam[6:9])
    F_trac1, F_trac2, F_lat = contact[0], contact[1], contact[2]
    n1s, n2s, _ = loads
    w1, w2 = n1s / (n1s + n2s), n2s / (n1s + n2s)  # the split rule of the lateral row
    F_lat1, F_lat2 = w1 * F_lat, w2 * F_lat
    return {"F_lat": F_lat, "F_lat1": F_lat1, "F_lat2": F_lat2, "F_trac1": F_trac1, "F_trac2": F_trac2,
            "Fg1_wx": c * F_trac1 - sn * F_lat1, "Fg1_wy": sn * F_trac1 + c * F_lat1,
            "Fg2_wx": c * F_trac2 - sn * F_lat2, "Fg2_wy": sn * F_trac2 + c * F_lat2}


_MASS_ORDER = ("m1", "m1", "J1", "mk", "mk", "Jz", "Jy", "mk", "mk", "Jz", "Jy")
"""The mass of each body coordinate (:data:`gaussopt.model.bodies.BODY_NAMES`), by name;
with a moving payload ``mp, mp, Jp`` follow."""


def _coordinate_masses(P, payload: bool) -> np.ndarray:
    """The mass of each body coordinate at each row, (nb, n) from P (NP, n)."""
    order = _MASS_ORDER + (("mp", "mp", "Jp") if payload else ())
    return P[[PARAM_NAMES.index(k) for k in order]]


def _constraint_columns(f: dict, P, payload: bool) -> dict[str, np.ndarray]:
    """Gauss's Z at the solution, eq. 18 from the total constraint forces on the body
    coordinates (massless ones left out), its platform part, and the constraint power.

    The sums over the coordinates are taken in their order, as ``np.sum(..., axis=0)``
    takes them; where the masses are the same at every row of the block (no load change
    in it), each coordinate's term divides by its one mass, and a massless coordinate's
    term (zero) is left out: the same numbers with a fraction of the work."""
    R = f["R"]
    mass = _coordinate_masses(P, payload)  # (nb, n)
    if mass.shape[1] and (mass == mass[:, :1]).all():
        m = mass[:, 0]
        terms = [R[k] ** 2 / m[k] for k in range(len(m)) if m[k] > 0]
        Z_eq18 = _in_order(terms, R.shape[1])
        Z_platform = _in_order([R[k] ** 2 / m[k] for k in range(3)], R.shape[1])
    else:
        pos = mass > 0
        Z_eq18 = np.sum(np.where(pos, R**2 / np.where(pos, mass, 1.0), 0.0), axis=0)
        Z_platform = np.sum(R[:3] ** 2 / mass[:3], axis=0)
    Xdot = f["Xdot"]
    power = _in_order([R[k] * Xdot[k] for k in range(R.shape[0])], R.shape[1])
    return {"Z": f["Z"].ravel(), "Z_eq18": 0.5 * Z_eq18, "Z_platform": 0.5 * Z_platform, "P_constraint": power}


def _in_order(terms: list[np.ndarray], n: int) -> np.ndarray:
    """The sum of the terms, added first to last (as ``np.sum(np.vstack(terms), axis=0)``
    adds them); zeros for none."""
    if not terms:
        return np.zeros(n)
    out = terms[0] + 0.0
    for term in terms[1:]:
        out += term
    return out


def _casters(N, loads) -> np.ndarray:
    """The casters' normal load [N]: their share follows the suspension force like the
    wheels' (``loads``: :func:`gaussopt.problem.robot.static_loads` of the parameters)."""
    n1s, n2s, n_c = loads
    return n_c * (N[0] + N[1]) / (n1s + n2s)


def _load_columns(result, f: dict, P, loads) -> dict[str, np.ndarray]:
    """Normal loads, the casters' share and the friction moments (eq. 16)."""
    N = f["N"]
    N_c = _casters(N, loads)
    # friction moments (eq. 16): applied for a rolling wheel, the multiplier when stuck
    delta = P[PARAM_NAMES.index("delta")]
    M_fr = np.where(result.stuck.T > 0, f["lam_f"], -delta * N * result.sign.T)
    return {"N1": N[0], "N2": N[1], "N_casters": N_c, "M_fr1": M_fr[0], "M_fr2": M_fr[1],
            "stuck1": result.stuck[:, 0].astype(int), "stuck2": result.stuck[:, 1].astype(int)}


def _budget_columns(result, f: dict, P) -> dict[str, np.ndarray]:
    """Powers and energies."""
    cur = result.x[:, 10:12]
    Rm = P[PARAM_NAMES.index("R")]
    powers, energies, E = f["P"], f["E"], result.energy
    return {"P_el1": result.U[:, 0] * cur[:, 0], "P_el2": result.U[:, 1] * cur[:, 1],
            "P_cu1": Rm * cur[:, 0] ** 2, "P_cu2": Rm * cur[:, 1] ** 2,
            "P_road": powers[2], "P_fric": powers[3], "P_slip": powers[4],
            "E_el": E[:, 0], "E_cu": E[:, 1], "E_road": E[:, 2], "E_fric": E[:, 3], "E_slip": E[:, 4],
            "E_kin": energies[0], "E_mag": energies[1]}


def _no_negative_zeros(out: dict, own: frozenset[str] = frozenset()) -> dict[str, np.ndarray]:
    """The columns with -0.0 made 0.0 (they are equal, but read oddly): in place for the
    columns named in ``own`` (arrays made for this table alone), as new arrays for the
    others."""
    for k, v in out.items():
        if np.asarray(v).dtype.kind == "f":
            out[k] = np.add(v, 0.0, out=v) if k in own else v + 0.0
    return out


_OWN_COLUMNS = frozenset(REACTION_COLUMNS + ROAD_REACTION_COLUMNS + PAYLOAD_COLUMNS) - {
    "t", "E_el", "E_cu", "E_road", "E_fric", "E_slip", "E_drive"}
"""The columns of :func:`reaction_columns` that are arrays of its own (computed, or views
of its copy of the row vectors), not views of the result's arrays."""


def reaction_columns(sim, result) -> dict[str, np.ndarray]:
    """Reactions, loads and powers at every row of a simulation (or of states that did not
    come from one: see :func:`row_vectors`).

    Parameters
    ----------
    sim : gaussopt.simulation.simulator.Simulator or ModelKind or None
        The simulator of ``result`` (for states without row vectors: the Functions that
        solve the step QP at them), or, for a simulation's rows, its model kind or None.
    result : gaussopt.simulation.result.SimulationResult

    Returns
    -------
    dict of (n,) arrays, keyed by :data:`REACTION_COLUMNS` (and :data:`ROAD_REACTION_COLUMNS`
    on a road, :data:`PAYLOAD_COLUMNS` with a moving payload).
    """
    rows = row_vectors(sim, result)
    payload = _payload(sim, rows)
    f = _fields(rows, payload)
    P = result.params.T
    psi = result.x[:, 2]
    c, sn = np.cos(psi), np.sin(psi)
    loads = static_loads(P)
    lam = f["lam"]
    out = {"t": result.t}
    out.update(_constraint_columns(f, P, payload))
    out.update(_contact_columns(result, f["N"], lam, P, c, sn, loads))
    out.update(_joint_columns(lam, c, sn, P[PARAM_NAMES.index("l")]))
    out.update(_load_columns(result, f, P, loads))
    out.update(_budget_columns(result, f, P))
    out["F_susp"] = f["F_b"][0]
    if payload:
        # the platform's force on the moving payload (platform frame) and its power
        fpx, fpy = _to_platform(c, sn, lam[9], lam[10])
        out.update({"RP_x": fpx, "RP_y": fpy, "MP": lam[11], "P_drive": f["P"][5],
                    "E_drive": result.energy[:, 5]})
    names = REACTION_COLUMNS + (ROAD_REACTION_COLUMNS if _road(sim) else ()) + (PAYLOAD_COLUMNS if payload else ())
    # the fields are this table's own copy of the rows (_fields); t and the energies are the result's
    return _no_negative_zeros({k: out[k] for k in names}, _OWN_COLUMNS)


def ensemble_columns(sim, result, names: tuple[str, ...] = ENSEMBLE_COLUMNS) -> dict[str, np.ndarray]:
    """:data:`ENSEMBLE_COLUMNS` (or those of them in ``names``) at every row of a
    simulation: the formulas of :func:`reaction_columns` on the same row vectors (the same
    numbers), and only the fields and columns asked for."""
    want = set(names)
    unknown = want - set(ENSEMBLE_COLUMNS)
    if unknown:
        raise KeyError(f"ensemble_columns: not an ensemble column: {', '.join(sorted(unknown))}")
    rows = row_vectors(sim, result)
    fields = (("lam",) if want & {"F_lat", "R12", "M12"} else ()) + \
        (("N",) if want & {"F_lat", "N1", "N2", "N_casters"} else ()) + (("F_b",) if "F_susp" in want else ())
    f = _fields(rows, _payload(sim, rows), fields)
    P = result.params.T
    out: dict[str, np.ndarray] = {}
    if "F_lat" in want:
        out["F_lat"] = _lateral(result, f["N"], f["lam"], P[PARAM_NAMES.index("mu")])
    if want & {"R12", "M12"}:
        psi = result.x[:, 2]
        c, sn = np.cos(psi), np.sin(psi)
        if "R12" in want:
            out["R12"] = np.hypot(*_to_platform(c, sn, *_resultant_force(f["lam"])))
        if "M12" in want:
            out["M12"] = _resultant_moment(f["lam"], c, sn, P[PARAM_NAMES.index("l")])
    for q, k in (("N1", 0), ("N2", 1)):
        if q in want:
            out[q] = f["N"][k]
    if "N_casters" in want:
        out["N_casters"] = _casters(f["N"], static_loads(P))
    if "F_susp" in want:
        out["F_susp"] = f["F_b"][0]
    return _no_negative_zeros({q: out[q] for q in ENSEMBLE_COLUMNS if q in out})


DRIFT_BLOCK = 1024
"""Rows per call of the compiled constraint residual (:func:`residual_rows`)."""
_DRIFT: dict = process_cache("reactions.drift")


def _drift_rows(kind: ModelKind) -> BufferedFunction:
    """:attr:`gaussopt.model.Model.constraint_residual` over :data:`DRIFT_BLOCK` rows,
    compiled (cached on disk by the model's kind and the source that builds it: a warm
    cache loads it without building the model) and called through its buffers."""
    if kind not in _DRIFT:
        def build():
            res = get_model(kind.road_points, kind.payload, kind.uniform).constraint_residual
            # the row Function goes in too: the map's code calls it by name
            return [res, res.map("drift_rows", "serial", DRIFT_BLOCK, [], [])]

        lib = compiled_by_source(f"gaussopt_drift{kind.tag}", f"kind {kind}", ["drift_rows"], build)
        _DRIFT[kind] = BufferedFunction(lib["drift_rows"])
    return _DRIFT[kind]


def residual_rows(sim, X: np.ndarray, P: np.ndarray) -> np.ndarray:
    """A(q) qdot (eq. 2) at every row: states X (n, 12), parameters P (n, NP) -> (3, n)
    [m/s] (:attr:`gaussopt.model.Model.constraint_residual`, compiled over blocks of
    :data:`DRIFT_BLOCK` rows, the last padded with its last row); ``sim``: a simulator or
    its model kind."""
    f = _drift_rows(sim if isinstance(sim, ModelKind) else sim.kind)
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
