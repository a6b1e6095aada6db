"""The package's one RK4 (gaussopt.model.integrator) against closed forms: the Taylor
polynomial of exp on a linear equation, exact quadratures of polynomials of degree <= 3,
the inputs at the start, middle and end of the step, and fourth-order convergence."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from gaussopt.model.integrator import rk4, rk4_combine


def test_one_step_of_a_linear_equation_is_the_taylor_polynomial_of_exp():
    lam, h = -1.3, 0.1
    (x1,) = rk4(lambda xs, u: (lam * xs[0],), (1.0,), h, (None, None, None))
    z = lam * h
    assert abs(x1 - (1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)) <= 1e-15


def test_parts_quadratures_and_inputs():
    """Two parts (t, y) with y' = u(t), inputs (u0, um, ue), and the quadratures of t^2 and
    t^3 (Simpson's rule on the stages: exact to degree 3)."""
    h, t0 = 0.25, 0.5
    u3 = (1.0, 3.0, 2.0)

    def rates(xs, u):
        t, y = xs
        return 1.0, u, t**2, t**3

    t1, y1, q2, q3 = rk4(rates, (t0, 0.0), h, u3)
    assert abs(t1 - (t0 + h)) <= 1e-15
    assert abs(y1 - h / 6 * (u3[0] + 4 * u3[1] + u3[2])) <= 1e-15
    assert abs(q2 - ((t0 + h) ** 3 - t0**3) / 3) <= 1e-15
    assert abs(q3 - ((t0 + h) ** 4 - t0**4) / 4) <= 1e-15


def test_fourth_order_on_a_nonlinear_equation():
    """y' = -y^2, y(0) = 1: y(t) = 1 / (1 + t); the error at t = 1 falls by 2^4 per halving."""
    errors = []
    for n in (10, 20, 40):
        y, h = 1.0, 1.0 / n
        for _ in range(n):
            (y,) = rk4(lambda xs, u: (-xs[0] ** 2,), (y,), h, (None, None, None))
        errors.append(abs(y - 0.5))
    rates_of_convergence = [math.log2(a / b) for a, b in zip(errors, errors[1:])]
    assert all(3.8 < r < 4.2 for r in rates_of_convergence), rates_of_convergence


def test_combine_is_the_step_on_symbols():
    """rk4_combine of the four stages' rates gives the same expression as rk4, and None
    gives the quadrature alone."""
    x, h = ca.SX.sym("x", 2), ca.SX.sym("h")
    A = ca.DM([[0.0, 1.0], [-2.0, -0.1]])
    k = []
    xs = x
    for a in (0.0, 0.5, 0.5, 1.0):
        xs = x + a * h * k[-1] if k else x
        k.append(ca.mtimes(A, xs))
    step = ca.Function("s", [x, h], [rk4_combine(x, h, *k)])
    ref = ca.Function("r", [x, h], list(rk4(lambda p, u: (ca.mtimes(A, p[0]),), (x,), h, (0, 0, 0))))
    x0 = np.array([0.3, -0.7])
    assert np.array_equal(np.array(step(x0, 0.05)), np.array(ref(x0, 0.05)))
    inc = ca.Function("i", [x, h], [rk4_combine(None, h, *k)])
    assert np.allclose(np.array(inc(x0, 0.05)) + x0[:, None], np.array(ref(x0, 0.05)), rtol=0, atol=1e-15)
