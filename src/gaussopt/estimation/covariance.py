"""The standard errors of a fit and what the log cannot tell.

Standard errors. At the optimum, the collocation equations make the states functions of
the estimated quantities P (the parameters and the free initial states); the Jacobian of
the weighted residuals along them is ``J = dr/dP + dr/dS dS/dP`` with
``dS/dP = -(dg/dS)^-1 dg/dP`` (implicit function theorem on the collocation equations g).
The covariance is ``s^2 (J' J)^-1`` with the residual variance
``s^2 = |r|^2 / (n_obs - n_P)``; the standard errors are the square roots of its diagonal
and the correlations its normalised entries.

Identifiability is reported, not hidden (:func:`identifiability`): a parameter whose
residual sensitivity is zero (the log carries no information about it), combinations the
log cannot separate (a singular value of the normalised Jacobian at rounding level, and
pairs with |correlation| above :data:`CORRELATION_LIMIT`), and parameters that end at a
bound.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

from ..problem.specs import IDENTIFIABLE

CORRELATION_LIMIT = 0.99
"""Pairs of parameters with |correlation| above this are reported as not separable by the
log (their estimates trade off against each other along the data)."""
RANK_TOL = 1e-8
"""A singular value of the column-normalised residual Jacobian below this fraction of the
largest marks a combination of the estimated quantities the log does not determine."""
NO_INFORMATION_TOL = 1e-12
"""A column of the residual Jacobian with a norm below this fraction of the largest: a
parameter the log carries no information about."""
BOUND_TOL = 1e-6
"""A parameter within this fraction of its scale from a bound is reported at the bound."""


def covariance(Jg, Jr, estimated, s2: float) -> tuple[np.ndarray, np.ndarray]:
    """The scaled covariance of the estimated quantities and the residual Jacobian along
    the collocation equations.

    Parameters
    ----------
    Jg : (ng, nw) sparse CasADi matrix
        The Jacobian of the collocation equations g by the scaled decision vector w.
    Jr : (n_r, nw) sparse CasADi matrix
        The Jacobian of the weighted residuals by w.
    estimated : (n_P,) int
        The indices in w of the estimated quantities (free initial states, then the
        parameters); the others are the states S, functions of them through g = 0.
    s2 : float
        The residual variance.

    Returns
    -------
    cov : (n_P, n_P)
        ``s2 (J' J)^-1`` (in the scaled quantities; a pseudo-inverse along directions the
        log does not determine).
    Jt : (n_r, n_P)
        ``J = dr/dP + dr/dS dS/dP`` with ``dS/dP = -(dg/dS)^-1 dg/dP``.
    """
    E = np.asarray(estimated, dtype=int).tolist()
    keep = np.ones(Jg.shape[1], dtype=bool)
    keep[E] = False
    S = np.flatnonzero(keep).tolist()
    X = ca.solve(Jg[:, S], -Jg[:, E], "csparse")
    Jt = np.array(Jr[:, E] + ca.mtimes(Jr[:, S], X))
    norms = np.linalg.norm(Jt, axis=0)
    safe = np.where(norms > 0, norms, 1.0)
    U_, sv, Vt = np.linalg.svd(Jt / safe, full_matrices=False)
    floor = max(sv.max(initial=0.0), 1e-300) * 1e-16
    inv = (Vt.T / np.maximum(sv, floor) ** 2) @ Vt
    cov = s2 * inv / np.outer(safe, safe)
    return cov, Jt


def identifiability(Jt: np.ndarray, keys, free_names, corr: np.ndarray, theta: np.ndarray, lo: np.ndarray,
                    hi: np.ndarray, scale: np.ndarray, free_scale: np.ndarray | None = None) -> list[dict[str, Any]]:
    """What the log cannot tell, as notes ``{kind, parameters, message, ...}``.

    Parameters
    ----------
    Jt : (n_r, n_P)
        The weighted residuals' Jacobian along the collocation equations, with respect to
        the scaled estimated quantities: the free initial states (``free_names``), then the
        parameters (``keys``).
    corr : (ntheta, ntheta)
        The parameters' correlation matrix.
    theta, lo, hi, scale : (ntheta,)
        The fitted values, bounds and scales (physical = scale * scaled) of the parameters.
    free_scale : (nfree,), optional
        The scales of the free initial states (default 1).

    Returns
    -------
    list of dict
        ``no_information``: a parameter whose column of ``Jt`` is zero (the log does not
        depend on it); ``undetermined``: a combination of the estimated quantities along
        which the residuals do not change to first order (a singular value of the
        column-normalised Jacobian below :data:`RANK_TOL` of the largest), given as
        ``combination``: relative changes d theta / theta of the parameters (absolute
        changes of the initial states), the largest 1; ``inseparable``: a pair of
        parameters with |correlation| > :data:`CORRELATION_LIMIT`; ``at_bound``: a parameter
        that ends at its lower or upper bound.
    """
    names = list(free_names) + list(keys)
    nf = len(free_names)
    fs = np.ones(nf) if free_scale is None else np.asarray(free_scale, dtype=float)
    notes: list[dict[str, Any]] = []
    norms = np.linalg.norm(Jt, axis=0)
    top = max(float(norms.max(initial=0.0)), 1e-300)
    silent = [j for j in range(len(names)) if norms[j] <= NO_INFORMATION_TOL * top]
    for j in silent:
        if j >= nf:
            notes.append({"kind": "no_information", "parameters": [names[j]], "undetermined": [names[j]],
                          "message": f"{names[j]}: the log carries no information about it (the fit's "
                                     "residuals do not depend on it); its value is where the solver left it, "
                                     "not an estimate"})
    live = [j for j in range(len(names)) if j not in silent]
    if live:
        A = Jt[:, live] / norms[live]
        _, sv, Vt = np.linalg.svd(A, full_matrices=False)
        for m in np.flatnonzero(sv < RANK_TOL * sv.max()):
            d_scaled = Vt[m] / norms[live]
            change = {}
            for j, dv in zip(live, d_scaled):
                if j < nf:
                    change[names[j]] = dv * fs[j]
                else:
                    k = j - nf
                    change[names[j]] = dv * scale[k] / theta[k] if theta[k] else dv * scale[k]
            big = max(abs(v) for k, v in change.items() if k in keys) if any(k in keys for k in change) else 0.0
            if big == 0.0:
                continue
            combo = {k: float(v / big) for k, v in change.items() if abs(v) > 0.05 * big}
            involved = [k for k in combo if k in keys]
            sym = {k: IDENTIFIABLE.get(k, k) for k in combo}
            lhs = " : ".join(f"d{sym[k]}" + (f"/{sym[k]}" if k in keys else "") for k in combo)
            rhs = " : ".join(f"{c:+.3g}" for c in combo.values())
            notes.append({"kind": "undetermined", "parameters": involved, "combination": combo,
                          "undetermined": involved,
                          "message": f"the log does not determine {', '.join(involved)}: the residuals do not "
                                     f"change when they move together as {lhs} = {rhs} (singular value "
                                     f"{sv[m] / sv.max():.2g} of the largest); only what is across that "
                                     "direction is determined"})
    n = len(keys)
    for a in range(n):
        for b in range(a + 1, n):
            rho = corr[a, b]
            if np.isfinite(rho) and abs(rho) > CORRELATION_LIMIT:
                notes.append({"kind": "inseparable", "parameters": [keys[a], keys[b]], "correlation": float(rho),
                              "message": f"{keys[a]} and {keys[b]} are barely separated by the log: correlation "
                                         f"{rho:+.6f} (their estimates trade off against each other; the stds "
                                         "include it, and a more varied excitation would separate them)"})
    for j, key in enumerate(keys):
        for side, bound in (("lower", lo[j]), ("upper", hi[j])):
            if math.isfinite(bound) and abs(theta[j] - bound) <= BOUND_TOL * max(abs(bound), scale[j]):
                notes.append({"kind": "at_bound", "parameters": [key], "bound": side, "value": float(bound),
                              "message": f"{key} ends at its {side} bound {bound:g}: the log pulls it beyond; its "
                                         "std is that of a free parameter and does not account for the bound"})
    return notes


POORLY_DETERMINED = 1.0
"""A direction of the estimated quantities whose standard deviation exceeds this many of
its units (relative changes d theta / theta of the parameters, the state's scale for the
initial states) is reported as not determined by the log."""


def poorly_determined(cov: np.ndarray, names, units: np.ndarray, keys, known=()) -> list[dict[str, Any]]:
    """The directions of the estimated quantities (the free initial states and the
    parameters together) that the log does not determine: the eigenvectors of the
    covariance, in units ``units`` (so the information matrix's smallest eigenvalues),
    whose standard deviation exceeds :data:`POORLY_DETERMINED`.

    Parameters
    ----------
    cov : (n_P, n_P)
        The covariance of the estimated quantities [SI].
    names : n_P str
        Their names: initial states (``V``, ``Omega``, ...) and parameter keys.
    units : (n_P,)
        The unit of each (the parameter's value for a relative change; the state's scale).
    keys : the parameter keys among ``names``
    known : names already reported as undetermined (their directions are not repeated)

    Returns
    -------
    list of dict
        Notes ``{kind: "poorly_determined", parameters, states, combination, std, message}``:
        ``combination`` the direction's components over 5 % of its largest, the largest 1;
        ``std`` its standard deviation in those units.
    """
    units = np.where(np.abs(units) > 0, np.abs(units), 1.0)
    C = cov / np.outer(units, units)
    if not np.all(np.isfinite(C)):
        return []
    lam, vec = np.linalg.eigh(0.5 * (C + C.T))
    notes = []
    for m in np.argsort(lam)[::-1]:
        if not lam[m] > POORLY_DETERMINED**2:
            break
        v = vec[:, m] / vec[np.argmax(np.abs(vec[:, m])), m]
        combo = {names[j]: float(v[j]) for j in range(len(names)) if abs(v[j]) > 0.05}
        if set(combo) <= set(known):
            continue
        params = [k for k in combo if k in keys]
        states = [k for k in combo if k not in keys]
        sym = {k: IDENTIFIABLE.get(k, k + "0") for k in combo}
        lhs = " : ".join(f"d{sym[k]}" + (f"/{sym[k]}" if k in keys else "") for k in combo)
        rhs = " : ".join(f"{c:+.3g}" for c in combo.values())
        what = ", ".join(params + [f"the initial {s}" for s in states])
        notes.append({"kind": "poorly_determined", "parameters": params, "states": states, "combination": combo,
                      "std": float(math.sqrt(lam[m])),
                      "message": f"the log does not determine {what}: along {lhs} = {rhs} the std is "
                                 f"{math.sqrt(lam[m]):.3g} (of the values; of the scales for initial states), "
                                 "so the estimate there is where the solver stopped, not a measurement; a "
                                 "longer or more varied excitation, or initial_state: given, would fix it"})
    return notes
