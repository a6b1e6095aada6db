"""The classical fourth-order Runge-Kutta step (RK4) of the package, on symbolic expressions.

One step of length h of a state made of parts ``(x_1, ..., x_n)`` (e.g. the robot's state
and its road state), with inputs held at the start, the middle and the end of the step:

    k1 = f(x, u_0),  k2 = f(x + h/2 k1, u_m),  k3 = f(x + h/2 k2, u_m),  k4 = f(x + h k3, u_e),
    x_next = x + h/6 (k1 + 2 k2 + 2 k3 + k4).

Rates beyond the state's parts are quadratures (e.g. powers, integrated into energies on
the same stages). :func:`rk4_combine` is the last line alone, for a step whose stages are
evaluated elsewhere (the road model's staged step).
"""

from __future__ import annotations

from typing import Any, Callable, Sequence


def rk4_combine(x, h, k1, k2, k3, k4):
    """RK4's combination of four stages' rates: ``x + h/6 (k1 + 2 k2 + 2 k3 + k4)``.

    Parameters
    ----------
    x : casadi.SX, casadi.MX or None
        The state at the start of the step; None for a quadrature (the integral over the
        step alone is returned).
    h : casadi.SX or float
        The step length [s].
    k1, k2, k3, k4 : casadi.SX or casadi.MX
        The rates at the four stages.
    """
    increment = h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return increment if x is None else x + increment


def rk4(rates: Callable[[tuple, Any], Sequence], x: Sequence, h, inputs3: Sequence) -> tuple:
    """One classical RK4 step of a state made of parts.

    Parameters
    ----------
    rates : callable
        ``rates(parts, inputs) -> (rate of part 1, ..., rate of part n, quadrature 1, ...)``:
        the rates of the state's parts at ``parts`` (a tuple like ``x``) with ``inputs``
        (one entry of ``inputs3``), and any further integrands.
    x : sequence
        The state's parts at the start of the step.
    h : casadi.SX or float
        The step length [s].
    inputs3 : sequence of 3
        The inputs at the start, the middle and the end of the step (the middle one serves
        the second and the third stage).

    Returns
    -------
    tuple
        The parts at the end of the step, then the integrals of the further rates over the
        step, in the order of ``rates``' outputs.
    """
    x = tuple(x)
    n = len(x)
    start, middle, end = inputs3
    k1 = tuple(rates(x, start))
    k2 = tuple(rates(tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k1[:n])), middle))
    k3 = tuple(rates(tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k2[:n])), middle))
    k4 = tuple(rates(tuple(xi + h * ki for xi, ki in zip(x, k3[:n])), end))
    return tuple(rk4_combine(x[j] if j < n else None, h, k1[j], k2[j], k3[j], k4[j]) for j in range(len(k1)))
