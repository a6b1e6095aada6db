"""The road of eq. 17 in the model: the suspension force and the normal loads it makes, the
road as pieces of polynomials read from a window, and the road model's staged RK4 step.

Road (eq. 17): the body's vertical displacement z on the suspension (stiffness ks,
damping cs) is driven by the road height h(s) at the distance travelled s. The suspension
force ``F_b = -ks (z - h) - cs (z' - h')`` changes the normal loads to
``N_k = N_k,static (1 + F_b / W)`` with W the robot's weight: the friction bounds and the
lateral split follow.

A model for a road (``build_model(ROAD_WINDOW)``) reads the road as a piecewise polynomial
(:data:`PIECE` numbers per piece: its origin and six coefficients, see :func:`piece_height`)
from a *window* of a fixed number of pieces that the simulator moves with the robot: a
window is a shared input, looked up by binary search in the grid of its breakpoints at
every RK4 stage (:func:`window_piece`, an MX operation), so that neither the graph nor
its evaluation grows with the road's length or resolution. ``step`` and ``step_rolling``
are then MX Functions that call the SX Functions ``stage``/``finish`` (and their rolling
twins) around those lookups; ``loads`` and ``report_row`` take the one piece under the
robot. The flat model (``build_model(2)``, no road) has none of this.
"""

from __future__ import annotations

import casadi as ca

from ..problem.robot import PARAM_NAMES, static_loads
from .bodies import NP, NQ, NX, Symbols

ROAD_STATE_NAMES = ("z", "zdot", "s")
"""Road state xr (3,): vertical displacement of the body z [m] and its rate [m/s] (eq. 17),
and the distance travelled s [m] (signed, along the heading)."""
PIECE = 7
"""Numbers per piece of a road window: its origin s_k [m] and the coefficients a_0 ... a_5 of
h(s) = sum_j a_j (s - s_k)^j [m^(1-j)] (:func:`piece_height`)."""
ROAD_WINDOW = 256
"""Pieces in the road window of a road model's :attr:`gaussopt.model.graph.Model.step` and
:attr:`gaussopt.model.graph.Model.step_rolling` (the event path's steps; the compiled loop
reads a larger one, see :data:`gaussopt.model.loop.LOOP_WINDOW`)."""
FAR = 1e15
"""A distance [m] beyond any the robot travels: the outer breakpoints of a window whose end
pieces reach to infinity."""
def road_loads(x, xr, P, grid, heights, table, where=None, height=None):
    """Suspension force (eq. 17) and normal loads at a state; see :attr:`gaussopt.model.graph.Model.loads`.
    ``where``: the moving payload's position (its weight is part of the static loads).
    The road height is ``table(s, grid, heights)`` (its slope by differentiation), or, with
    ``height``, ``height(s) -> (h, dh/ds)``."""
    q, qd = x[0:NQ], x[NQ : 2 * NQ]
    V = ca.cos(q[2]) * qd[0] + ca.sin(q[2]) * qd[1]
    z, zd, sr = xr[0], xr[1], xr[2]
    if height is None:
        h = table(sr, grid, heights)
        hdot = ca.jacobian(h, sr) * V
    else:
        h, dh = height(sr)
        hdot = dh * V
    Fb = -P["ks"] * (z - h) - P["cs"] * (zd - hdot)
    n1, n2, _ = static_loads([P[k] for k in PARAM_NAMES], where)
    W = (P["m1"] + 2 * P["mk"] + P["mp"]) * P["g"]
    scale = 1 + Fb / W
    N = ca.vertcat(ca.fmax(n1 * scale, 0), ca.fmax(n2 * scale, 0))
    return N, Fb, h, hdot, V


def piece_height(piece, s):
    """The road height of eq. 17 and its slope on one piece of a road window.

    Parameters
    ----------
    piece : SX or MX (PIECE,)
        ``(s_k, a_0, ..., a_5)``: h(s) = sum_j a_j (s - s_k)^j [m], s_k [m], a_j [m^(1-j)].
    s : SX or MX scalar
        Distance travelled [m].

    Returns
    -------
    h : scalar
        Road height [m] (Horner's rule).
    dh : scalar
        Slope dh/ds [-].
    """
    t = s - piece[0]
    h = piece[6]
    for j in (5, 4, 3, 2, 1):
        h = piece[j] + t * h
    dh = 5 * piece[6]
    for j in (4, 3, 2, 1):
        dh = j * piece[j + 1] + t * dh
    return h, dh


def window_piece(grid, pieces, s, uniform: bool = False):
    """The piece of a road window under s (an MX lookup: a compiled Function reads the window
    in place, whatever its size).

    Parameters
    ----------
    grid : MX (n + 1,)
        The window's breakpoints [m], strictly increasing: piece k holds
        ``grid[k] <= s < grid[k + 1]``.
    pieces : MX (PIECE n,)
        Piece k is ``pieces[PIECE k : PIECE (k + 1)]`` (see :func:`piece_height`).
    s : MX scalar
        Distance travelled [m].
    uniform : bool
        Equally spaced breakpoints: k is computed from s, grid[0] and grid[n]; else found by
        binary search (``casadi.low``).

    Returns
    -------
    MX (PIECE,)
        The piece. Below ``grid[1]`` it is piece 0 and from ``grid[n - 1]`` on piece n - 1,
        so a window is valid for ``grid[0] <= s < grid[n]``. At a breakpoint rounding may
        give either neighbour: the pieces of a smooth road agree there, and a table's steps
        are split at its kinks.
    """
    k = ca.low(grid, s, {"lookup_mode": "exact" if uniform else "binary"})
    return pieces[PIECE * k + ca.DM(list(range(PIECE)))]


def piece_loads(x, xr, P, piece, where=None):
    """:func:`road_loads` with the road height and slope from one road piece."""
    return road_loads(x, xr, P, None, None, None, where, lambda s_: piece_height(piece, s_))


def road_step(stage, finish, x, xr, U, p, grid, pieces, sigma, s, slip, vs, h, dU, rp3, uniform=False, first=None):
    """One classical RK4 step on a road window (MX expressions): ``stage`` at the four
    stages, each with the window's piece under the stage's distance s, then ``finish``.
    The stages' states, voltages and payload states are those of
    :func:`gaussopt.model.integrator.rk4`.

    ``first``: a hook for the first stage, ``first(piece) -> (kx, kr, pw, extra)`` in place
    of ``stage`` at the step's start (the compiled loop's, which also returns the row vector
    there); the step's outputs are then followed by ``extra``."""
    half = 0.5 * h
    Um, Ue = U + half * dU, U + h * dU
    r0, rm, re = rp3[0:6], rp3[6:12], rp3[12:18]
    kx, kr = ca.MX.zeros(NX), ca.MX.zeros(3)
    K, R, Pw = [], [], []
    extra = None
    for a, uu, rr in ((0.0, U, r0), (half, Um, rm), (half, Um, rm), (h, Ue, re)):
        if first is not None and not K:  # the step's start, by the hook
            kx, kr, pw, extra = first(window_piece(grid, pieces, xr[2], uniform))
        else:
            piece = window_piece(grid, pieces, xr[2] + a * kr[2], uniform)
            kx, kr, pw = stage(x, xr, kx, kr, a, uu, p, piece, sigma, s, slip, vs, rr)
        K.append(kx)
        R.append(kr)
        Pw.append(pw)
    out = finish(x, xr, ca.horzcat(*K), ca.horzcat(*R), ca.horzcat(*Pw), h, p, sigma, slip, re)
    return out if first is None else (*out, extra)


STEP_IN = ("x", "xr", "U", "p", "grid", "pieces", "sigma", "s", "slip", "vs", "h", "dU", "rp3")
"""Inputs of a road model's :attr:`gaussopt.model.graph.Model.step` and
:attr:`gaussopt.model.graph.Model.step_rolling`."""


def road_step_function(name: str, stage: ca.Function, finish: ca.Function, window: int,
                       uniform: bool) -> ca.Function:
    """:func:`road_step` as a Function with the inputs :data:`STEP_IN` and a window of
    ``window`` pieces, outputs (x_next, xr_next, dE)."""
    sizes = {"x": NX, "xr": 3, "U": 2, "p": NP, "grid": window + 1, "pieces": PIECE * window, "sigma": 2,
             "s": 2, "slip": 3, "vs": 3, "h": 1, "dU": 2, "rp3": 18}
    sym = {k: ca.MX.sym(k, sizes[k]) for k in STEP_IN}
    out = road_step(stage, finish, *(sym[k] for k in STEP_IN), uniform)
    return ca.Function(name, [sym[k] for k in STEP_IN], list(out), list(STEP_IN), ["x_next", "xr_next", "dE"])


def loads_function(S: Symbols, road_points: int):
    """The road state's symbol xr, the road inputs (symbols and names: the flat model's
    two-point table ``grid, heights``, or the ``piece`` under the robot), the loads
    (N, F_b) as expressions, and the Function ``loads``."""
    x, p, rp, P = S.x, S.p, S.rp, S.P
    xr = ca.SX.sym("xr", 3)
    where = (rp[0], rp[1]) if S.payload else None
    if road_points == 2:  # a flat road (the two-point table of no road): no lookup at all
        grid = ca.SX.sym("grid", road_points)
        heights = ca.SX.sym("heights", road_points)
        table = lambda s_, g_, h_: ca.SX(0)  # noqa: E731
        Nr, Fb, hr, hdr, Vr = road_loads(x, xr, P, grid, heights, table, where)
        road_in, road_names = [grid, heights], ["grid", "heights"]
    elif road_points > 2:  # the piece of the road window under the robot (see window_piece)
        piece = ca.SX.sym("piece", PIECE)
        Nr, Fb, hr, hdr, Vr = piece_loads(x, xr, P, piece, where)
        road_in, road_names = [piece], ["piece"]
    else:
        raise ValueError(f"build_model: road_points is 2 (flat) or a window of more pieces, got {road_points}")
    loads = ca.Function("loads", [x, xr, p, *road_in, rp], [Nr, Fb, hr, hdr],
                        ["x", "xr", "p", *road_names, "rp"], ["N", "F_b", "h", "hdot"])
    return xr, road_in, road_names, loads
