"""Student's t quantile for integer degrees of freedom, from the exact finite series of its
distribution (Abramowitz and Stegun 26.7.3, 26.7.4) inverted by safeguarded Newton steps:
the confidence interval of a mean without importing ``scipy.special`` (a third of a second
of a process's start).

With theta = atan(t / sqrt(nu)), P(|T| <= t) is, for even nu,
sin(theta) (1 + 1/2 cos^2 + 1 3 / (2 4) cos^4 + ... + 1 3 ... (nu - 3) / (2 4 ... (nu - 2)) cos^(nu - 2)),
and for odd nu, 2 / pi (theta + sin(theta) (cos + 2/3 cos^3 + ... + 2 4 ... (nu - 3) /
(1 3 ... (nu - 2)) cos^(nu - 2))) (theta alone for nu = 1). The series has nu / 2 positive
terms (:data:`SERIES_DF`); the quantile agrees with ``scipy.special.stdtrit`` to rounding
(within 1e-13 relative for p up to 0.975, 2e-13 at 0.995).
"""

from __future__ import annotations

import math

SERIES_DF = 1000
"""Degrees of freedom below which the series is summed (at most 500 terms); from
there on the quantile is the normal one's with the Cornish-Fisher terms to 1/nu^4 (Abramowitz
and Stegun 26.7.5), within 4e-15 relative of the exact one for p up to 0.995, where the
series' rounding would grow with its length."""


def two_sided_cdf(t: float, df: int) -> float:
    """P(|T| <= t) for Student's t with ``df`` degrees of freedom, t >= 0."""
    theta = math.atan(t / math.sqrt(df))
    s, c2 = math.sin(theta), math.cos(theta) ** 2
    if df % 2 == 0:
        term = total = 1.0
        for k in range(1, df // 2):
            term *= c2 * (2 * k - 1) / (2 * k)
            total += term
        return s * total
    if df == 1:
        return 2.0 * theta / math.pi
    term = total = math.cos(theta)
    for k in range(1, (df - 1) // 2):
        term *= c2 * (2 * k) / (2 * k + 1)
        total += term
    return 2.0 / math.pi * (theta + s * total)


def _density(t: float, df: int) -> float:
    log_c = math.lgamma((df + 1) / 2) - math.lgamma(df / 2) - 0.5 * math.log(df * math.pi)
    return math.exp(log_c - (df + 1) / 2 * math.log1p(t * t / df))


def normal_quantile(p: float) -> float:
    """The ``p`` quantile of the standard normal distribution, 0.5 <= p < 1: Newton's steps
    on Phi(z) = erfc(-z / sqrt(2)) / 2 from z = 0 (it converges from below, Phi being
    concave there)."""
    z = 0.0
    for _ in range(100):
        step = (0.5 * math.erfc(-z / math.sqrt(2.0)) - p) * math.sqrt(2.0 * math.pi) * math.exp(0.5 * z * z)
        z -= step
        if abs(step) <= 1e-16 * max(z, 1.0):
            break
    return z


def _cornish_fisher(z: float, df: int) -> float:
    """The t quantile from the normal one ``z`` (Abramowitz and Stegun 26.7.5)."""
    g1 = (z**3 + z) / 4
    g2 = (5 * z**5 + 16 * z**3 + 3 * z) / 96
    g3 = (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / 384
    g4 = (79 * z**9 + 776 * z**7 + 1482 * z**5 - 1920 * z**3 - 945 * z) / 92160
    return z + g1 / df + g2 / df**2 + g3 / df**3 + g4 / df**4


def t_quantile(p: float, df: int) -> float:
    """The ``p`` quantile of Student's t with ``df`` (a positive integer) degrees of
    freedom, for 0.5 <= p < 1 (as ``scipy.special.stdtrit(df, p)``)."""
    if df < 1 or int(df) != df:
        raise ValueError(f"degrees of freedom: expected a positive integer, got {df!r}")
    if not 0.5 <= p < 1.0:
        raise ValueError(f"p: expected a probability in [0.5, 1), got {p!r}")
    df = int(df)
    guess = _cornish_fisher(normal_quantile(p), df)
    if df >= SERIES_DF:
        return guess
    target = 2.0 * p - 1.0  # P(|T| <= t)
    lo, hi = 0.0, math.inf
    t = guess
    for _ in range(200):
        a = two_sided_cdf(t, df)
        if a < target:
            lo = t
        else:
            hi = t
        step = (a - target) / (2.0 * _density(t, df))
        nxt = t - step
        if not lo < nxt < hi:  # outside the bracket: bisect (or grow it)
            nxt = 0.5 * (lo + hi) if math.isfinite(hi) else 2.0 * lo + 1.0
        if abs(nxt - t) <= 4e-16 * t:
            return nxt
        t = nxt
    return t
