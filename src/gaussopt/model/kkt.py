"""Gauss's measure of constraint Z (eq. 5), the step QP over the bodies' accelerations, and
its closed-form KKT solve (accelerations and multipliers from one solve).

The QP is ``min Z(Xdd)`` subject to ``G Xdd + gamma = 0`` (the held constraint rows, see
:mod:`gaussopt.model.bodies`) and the stick rows ``Ef Xdd = 0`` of the stuck wheels; its
KKT system

    H Xdd + g = G' lam + Ef' lam_f,  G Xdd = -gamma (held rows),
    sigma_k Ef_k Xdd + (1 - sigma_k) lam_f,k = 0

is solved in closed form (:func:`kkt_solve`).
"""

from __future__ import annotations

import casadi as ca

from .bodies import SPIN, Symbols, applied_forces, constraint_rows

def gauss_Z(Xdd, Mdiag, F):
    """Gauss's measure of constraint, eq. 5, literally:
    Z = 1/2 sum_j m_j (Xdd_j - F_j / m_j)^2 over the bodies' coordinates.

    A coordinate with no applied force contributes 1/2 m_j Xdd_j^2. A massless coordinate
    (a wheel's yaw with Jz = 0, a wheel's translation with mk = 0) contributes
    -F_j Xdd_j, the limit of the expanded term 1/2 (m_j Xdd_j^2 - 2 F_j Xdd_j + F_j^2/m_j)
    without its constant: its applied force is balanced by its constraint force, and no
    division by zero occurs."""
    terms = []
    for j in range(Xdd.numel()):
        m = Mdiag[j]
        if F[j].is_zero():
            terms.append(m * Xdd[j] ** 2)
        else:
            m_safe = ca.if_else(m > 0, m, 1)
            terms.append(ca.if_else(m > 0, m * (Xdd[j] - F[j] / m_safe) ** 2, -2 * F[j] * Xdd[j]))
    return 0.5 * ca.sum1(ca.vertcat(*terms))


def gauss_quadratic(Mdiag, F):
    """Gauss's Z (eq. 5, :func:`gauss_Z`) as the quadratic form
    ``Z(Xdd) = 1/2 Xdd' H Xdd + g' Xdd + Z0``, from its terms written out,
    1/2 m_j (Xdd_j - F_j / m_j)^2 = 1/2 m_j Xdd_j^2 - F_j Xdd_j + 1/2 F_j^2 / m_j:
    ``H = diag(m)``, ``g = -F`` and ``Z0 = sum 1/2 F_j^2 / m_j`` over the coordinates with
    m_j > 0 (a massless coordinate's term is -F_j Xdd_j). The Hessian and gradient of
    :func:`gauss_Z`, exactly, with no division by a mass.

    Returns
    -------
    H : SX (n x n), g : SX (n,), Z0 : SX
    """
    n = Mdiag.numel()
    z0 = []
    for j in range(n):
        if not F[j].is_zero():
            m = Mdiag[j]
            z0.append(ca.if_else(m > 0, 0.5 * F[j] ** 2 / ca.if_else(m > 0, m, 1), 0))
    Z0 = ca.sum1(ca.vertcat(*z0)) if z0 else ca.SX(0)
    return ca.densify(ca.diag(Mdiag)), -F, Z0


def qp_functions(S: Symbols, Xq, Xdq, Mdiag, bounds):
    """The step QP on the state: its data (H, g0, G, gamma, Ef) and Z as expressions, the
    symbol Xdd of Z, and the Functions ``qp_slip`` and ``qp``. ``bounds``: the contacts'
    friction bounds (a sliding contact adds its Coulomb force along its row to g)."""
    x, q, qd, cur, p, N, sigma, s, slip, vs, rp, P = (S.x, S.q, S.qd, S.cur, S.p, S.N, S.sigma, S.s, S.slip, S.vs,
                                                       S.rp, S.P)
    nb = S.nb
    # constraints written in free body coordinates, then evaluated on the state
    Xs = ca.SX.sym("X", nb)
    Xds = ca.SX.sym("Xd", nb)
    G_s, gam_s = constraint_rows(Xs, Xds, P, S.rpl)
    G = ca.substitute(G_s, ca.vertcat(Xs, Xds), ca.vertcat(Xq, Xdq))
    gam = ca.substitute(gam_s, ca.vertcat(Xs, Xds), ca.vertcat(Xq, Xdq))

    # Z over the bodies' accelerations; a sliding contact adds its Coulomb force along its row
    F = applied_forces(q, qd, cur, P, N, sigma, s, nb) - ca.mtimes(G[6:9, :].T, slip * bounds * vs)
    Xdd = ca.SX.sym("Xdd", nb)
    Z = gauss_Z(Xdd, Mdiag, F)
    H, g0, Z0 = gauss_quadratic(Mdiag, F)
    Ef = ca.SX.zeros(2, nb)
    for k in range(2):
        Ef[k, SPIN[k]] = 1
    io = ["x", "p", "N", "sigma", "s"]
    qp_slip = ca.Function(
        "qp_slip", [x, p, N, sigma, s, slip, vs, rp], [H, g0, G, gam, Ef, Z0],
        io + ["slip", "vs", "rp"], ["H", "g", "G", "gamma", "Ef", "Z0"],
    )
    qp = ca.Function("qp", [x, p, N, sigma, s], qp_slip(x, p, N, sigma, s, S.zero3, S.zero3, S.zero6), io,
                     ["H", "g", "G", "gamma", "Ef", "Z0"])
    return (H, g0, G, gam, Ef, Z, Xdd), qp_slip, qp


def kkt_functions(S: Symbols, H, g0, G, gam, Ef, Z, Xdd):
    """The KKT solution (Xdd, lam) as expressions and the Functions ``kkt_slip`` and
    ``kkt`` of the step QP (:func:`qp_functions`' data)."""
    x, p, N, sigma, s, slip, vs, rp = S.x, S.p, S.N, S.sigma, S.s, S.slip, S.vs, S.rp
    joint_rows = list(range(6)) + (list(range(9, 12)) if S.payload else [])
    joined = list(JOINED) + ([11, 12, 13] if S.payload else [])
    Xdd_sol, lam, lam_f = kkt_solve(H, g0, G, gam, Ef, sigma, 1 - slip, joint_rows, joined)
    Z_sol = ca.substitute(Z, Xdd, Xdd_sol)
    io = ["x", "p", "N", "sigma", "s"]
    kkt_slip = ca.Function(
        "kkt_slip", [x, p, N, sigma, s, slip, vs, rp], [Xdd_sol, lam, lam_f, Z_sol, -g0],
        io + ["slip", "vs", "rp"], ["Xdd", "lam", "lam_f", "Z", "F"],
    )
    kkt = ca.Function("kkt", [x, p, N, sigma, s], kkt_slip(x, p, N, sigma, s, S.zero3, S.zero3, S.zero6), io,
                      ["Xdd", "lam", "lam_f", "Z", "F"])
    return Xdd_sol, lam, kkt_slip, kkt


JOINED = (3, 4, 5, 7, 8, 9)
"""Body coordinates fixed by the joint rows 0-5 (wheel centres and yaws), in row order."""


def kkt_solve(H, g, G, gam, Ef, sigma, held, joint_rows, joined):
    """Solve the KKT system of the step QP by block elimination of the joint rows.

    The joint rows read ``Xdd_D = -Gj_P Xdd_P - gamma_j`` (their block on the joined
    coordinates D is the identity), so ``Xdd = S Xdd_P + s0``. The reduced KKT system in
    the 5 primary coordinates, with the 3 rolling rows and the 2 stick rows, is solved in
    closed form, and the joint multipliers follow from the joined rows of the stationarity
    condition: ``lam_j = (H Xdd + g - Gr' lam_r - Ef' lam_f)_D``. A rolling row whose
    contact slides (``held = 0``) reads ``lam_r = 0`` instead, like the stick rows. The
    result is the exact solution of the full system (no regularisation); it only avoids a
    symbolic factorisation of the full matrix.
    """
    nb = H.size1()
    P = [j for j in range(nb) if j not in joined]
    D = list(joined)
    Gj, Gr = G[joint_rows, :], G[6:9, :]
    gj, gr = gam[joint_rows], gam[6:9]
    if not _is_identity(Gj[:, D]):
        raise RuntimeError("joint rows are not in the expected explicit form")
    S = ca.SX.zeros(nb, len(P))
    s0 = ca.SX.zeros(nb)
    for a, j in enumerate(P):
        S[j, a] = 1
    S[D, :] = -Gj[:, P]
    s0[D] = -gj
    Hr = ca.mtimes([S.T, H, S])
    gred = ca.mtimes(S.T, ca.mtimes(H, s0) + g)
    Grr = ca.mtimes(Gr, S)
    grr = gr + ca.mtimes(Gr, s0)
    Efr = ca.mtimes(Ef, S)
    nr = 3
    K = ca.blockcat(
        [
            [Hr, -Grr.T, -Efr.T],
            [ca.diag(held) @ Grr, ca.diag(1 - held), ca.SX.zeros(nr, 2)],
            [ca.diag(sigma) @ Efr, ca.SX.zeros(2, nr), ca.diag(1 - sigma)],
        ]
    )
    sol = ca.solve(K, ca.vertcat(-gred, -held * grr, ca.SX.zeros(2)))
    XP, lam_r, lam_f = sol[: len(P)], sol[len(P) : len(P) + nr], sol[len(P) + nr :]
    Xdd = ca.mtimes(S, XP) + s0
    resid = ca.mtimes(H, Xdd) + g - ca.mtimes(Gr.T, lam_r) - ca.mtimes(Ef.T, lam_f)
    lam_j = resid[D]
    lam = ca.SX.zeros(G.size1())
    lam[joint_rows] = lam_j
    lam[6:9] = held * lam_r  # exactly 0 for a sliding contact
    return Xdd, lam, sigma * lam_f  # exactly 0 for a rolling wheel


def _is_identity(M) -> bool:
    M = ca.simplify(ca.SX(M))
    if M.size1() != M.size2():
        return False
    n = M.size1()
    return all(
        M[i, j].is_constant() and float(ca.DM(M[i, j])) == (1.0 if i == j else 0.0)
        for i in range(n) for j in range(n)
    )


def rolling_multipliers(kkt_slip: ca.Function, payload: bool) -> ca.Function:
    """The multipliers ``lam`` of :attr:`gaussopt.model.graph.Model.kkt_slip` at a row where
    both wheels roll and no contact slides (``sigma = slip = 0``; with no moving payload,
    ``rp = 0``):
    ``(x, p, N, s, vs[, rp]) -> lam``. The zeros are put into kkt_slip's own graph, so
    CasADi drops the products with them and the terms they cancel (about 20 % of the
    operations) and the nodes that remain are the same operations on the same values:
    the same numbers, bit for bit, as kkt_slip on such a row (tested)."""
    ins, names = kkt_slip.sx_in(), kkt_slip.name_in()
    fixed = {"sigma", "slip"} | (set() if payload else {"rp"})
    args = [ca.DM.zeros(v.shape) if n in fixed else v for n, v in zip(names, ins)]
    lam = kkt_slip.call(args)[kkt_slip.name_out().index("lam")]
    kept = [(n, v) for n, v in zip(names, ins) if n not in fixed]
    return ca.Function("kkt_rolling_lam", [v for _, v in kept], [lam], [n for n, _ in kept], ["lam"])
