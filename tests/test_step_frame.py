"""The fast path's step QP in the platform frame: Gauss's Z as a quadratic form, the same
scalar in any frame, and the stage accelerations against the world-frame KKT solve."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from gaussopt.model.cache import get_model
from gaussopt.model.graph import NB, ROAD_WINDOW, gauss_Z, platform_frame_state
from gaussopt.model.kkt import gauss_quadratic
from gaussopt.problem.robot import PARAM_NAMES, default_robot

ROT_BLOCKS = ((0, 1), (3, 4), (7, 8))
"""The (x, y) pairs of the body coordinates: platform C1, wheel 1, wheel 2."""


def _robot(payload: bool, e: float = 0.0) -> np.ndarray:
    p = default_robot().vector()
    p[PARAM_NAMES.index("e")] = e
    if payload:
        p[PARAM_NAMES.index("mp")], p[PARAM_NAMES.index("Jp")] = 20.0, 0.4
    return p


def _rolling_state(rng, psi):
    V, Om, l, r = rng.normal(), rng.normal(), 0.25, 0.08
    x = np.concatenate([rng.normal(size=2), [psi], rng.normal(size=2),
                        [V * np.cos(psi), V * np.sin(psi), Om, (V + l * Om) / r, (V - l * Om) / r],
                        20 * rng.normal(size=2)])
    return x


def test_gauss_quadratic_is_the_taylor_expansion_of_Z():
    """H, g, Z0 of gauss_quadratic are the Hessian, the gradient at 0 and the value at 0 of
    eq. 5 as written (gauss_Z, by automatic differentiation), massless coordinates included,
    and Z(Xdd) = 1/2 Xdd' H Xdd + g' Xdd + Z0 at random accelerations."""
    rng = np.random.default_rng(5)
    n = 6
    X, m, F = ca.SX.sym("X", n), ca.SX.sym("m", n), ca.SX.sym("F", n)
    Fz = ca.vertcat(F[0], 0, F[2], F[3], F[4], F[5])  # one coordinate without applied force
    Z = gauss_Z(X, m, Fz)
    H, g = ca.hessian(Z, X)
    H0, g0, Z0 = gauss_quadratic(m, Fz)
    ad = ca.Function("ad", [X, m, F], [H, ca.substitute(g, X, ca.DM.zeros(n)), ca.substitute(Z, X, ca.DM.zeros(n)), Z])
    cf = ca.Function("cf", [X, m, F], [H0, g0, Z0, Z0 + ca.dot(g0, X) + 0.5 * ca.dot(X, ca.mtimes(H0, X))])
    for masses in ([60.0, 60.0, 4.0, 1.5, 0.005, 0.2], [60.0, 0.0, 4.0, 0.0, 0.005, 0.0]):
        for _ in range(5):
            args = (rng.normal(size=n), np.array(masses), 10 * rng.normal(size=n))
            a = [np.array(v) for v in ad(*args)]
            b = [np.array(v) for v in cf(*args)]
            for va, vb in zip(a, b):
                assert np.allclose(va, vb, rtol=1e-13, atol=1e-12 * (1 + np.abs(va).max()))


@pytest.mark.parametrize("payload", [False, True])
def test_Z_is_the_same_scalar_in_the_platform_frame(payload):
    """The step QP at the platform-frame state (platform_frame_state) is the world-frame QP
    with the bodies' accelerations rotated by -psi: Z(R' Xdd) there equals Z(Xdd) here, for
    random accelerations, headings and a lateral centre-of-mass offset."""
    m = get_model(2, payload)
    rng = np.random.default_rng(6)
    p = _robot(payload, e=0.03)
    xs = ca.SX.sym("x", 12)
    to_platform = ca.Function("xB", [xs], [platform_frame_state(xs)])
    for psi in (-2.9, -1.0, 0.0, 0.7, 2.2, 3.1):
        x = _rolling_state(rng, psi)
        N, s = np.array([300.0, 250.0]), np.sign(rng.normal(size=2))
        rp = rng.normal(size=6) * 0.1 if payload else np.zeros(6)
        xB = np.array(to_platform(x)).ravel()
        assert xB[2] == 0.0 and np.isclose(xB[5], x[5] * np.cos(psi) + x[6] * np.sin(psi))
        world = [np.array(v) for v in m.qp_slip(x, p, N, [0, 0], s, [0, 0, 0], [1, 1, 1], rp)]
        plat = [np.array(v) for v in m.qp_slip(xB, p, N, [0, 0], s, [0, 0, 0], [1, 1, 1], rp)]
        c, sn = np.cos(psi), np.sin(psi)
        Rt = np.eye(m.nb)
        for i, j in ROT_BLOCKS + (((11, 12),) if payload else ()):
            Rt[np.ix_([i, j], [i, j])] = [[c, sn], [-sn, c]]
        for _ in range(5):
            X = 10 * rng.normal(size=m.nb)

            def Z(qp, Xdd):
                H, g, Z0 = qp[0], qp[1].ravel(), float(qp[5].item())
                return Z0 + g @ Xdd + 0.5 * Xdd @ H @ Xdd

            zw, zp = Z(world, X), Z(plat, Rt @ X)
            assert abs(zw - zp) <= 1e-12 * (abs(zw) + 1.0)


@pytest.mark.parametrize("payload", [False, True])
def test_platform_frame_stage_equals_world_frame_kkt(payload):
    """The fast path's stage rates (the step QP in the null space, in the platform frame)
    equal the state derivative from the closed-form KKT solve of the world-frame QP, at
    random rolling states and headings, with a lateral centre-of-mass offset."""
    m = get_model(ROAD_WINDOW, payload, True)
    rng = np.random.default_rng(7)
    p = _robot(payload, e=0.03)
    piece = np.zeros(7)
    worst = 0.0
    for psi in np.linspace(-3.1, 3.1, 13):
        x = _rolling_state(rng, psi)
        xr = np.array([0.002, -0.01, 0.0])
        U, s = 12 * rng.normal(size=2), np.sign(rng.normal(size=2))
        rp = rng.normal(size=6) * 0.1 if payload else np.zeros(6)
        xdot = np.array(m.stage_rolling(x, xr, np.zeros(12), np.zeros(3), 0.0, U, p, piece, [0, 0], s,
                                        [0, 0, 0], [1, 1, 1], rp)[0]).ravel()
        N = np.array(m.loads(x, xr, p, piece, rp)[0]).ravel()
        ref = np.array(m.accel_slip(x, U, p, N, [0, 0], s, [0, 0, 0], [1, 1, 1], rp)).ravel()
        assert NB == 11
        worst = max(worst, float(np.abs(xdot - ref).max() / np.abs(ref).max()))
    assert worst <= 1e-12, worst
