"""How a tracked run judges itself: its error against the open loop's, its final error, the
time its voltages spend at the bound, the controller's QP failures and missed deadlines, and
whether its plan can follow the target at all.

A closed loop has **diverged** when, with both loops run to their end,

- its tracking error at the end exceeds :data:`DIVERGED_ERROR_M` (the error grew and stayed
  large), or
- its rms tracking error exceeds the open loop's by more than :data:`OPEN_LOOP_MARGIN_M`
  (the controller made the plan's own voltages worse).

A ``track`` run that diverged ends with ``status: diverged`` (``success: false``); the
``open_loop`` controller is judged but never diverges (it is the plan's voltages).

A plan **misses its target** when the controller's own model, run under the plan's voltages
from the initial state (the plan's nominal trajectory), is farther than
:data:`PLAN_MISS_TOLERANCE_M` from the target at some instant of [0, T]: no controller
tracking that plan can reach the target either, and the run's errors are mostly the plan's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .plan import Plan

DIVERGED_ERROR_M = 1.0
"""A closed loop whose tracking error at its end exceeds this [m] diverged."""

OPEN_LOOP_MARGIN_M = 0.01
"""A closed loop whose rms tracking error exceeds the open loop's by more than this [m]
diverged (10 mm: above the rounding and noise level of loops that track to a few mm)."""

PLAN_MISS_TOLERANCE_M = 0.05
"""A plan whose nominal trajectory is farther than this [m] from the target at some instant
misses its target (a warning and ``plan_misses_target`` in ``summary.json``)."""

BOUND_FRACTION = 1.0 - 1e-6
"""A voltage is at the bound when ``|U| >= BOUND_FRACTION * bound``."""


def plan_miss(plan: Plan) -> float:
    """The largest distance [m] of the plan's nominal trajectory from the target over the
    grid points of [0, T]."""
    keep = plan.t <= plan.duration + 1e-12
    t = plan.t[keep]
    if t.size == 0:
        return math.nan
    ref = plan.reference(t)
    return float(np.max(np.hypot(plan.z[0, keep] - ref[:, 0], plan.z[1, keep] - ref[:, 1])))


def at_bound_rows(U1: np.ndarray, U2: np.ndarray, bound: float) -> int:
    """The rows at which a voltage [V] is at the bound [V] (:data:`BOUND_FRACTION`)."""
    lim = BOUND_FRACTION * bound
    return int(np.count_nonzero((np.abs(U1) >= lim) | (np.abs(U2) >= lim)))


def qp_failures(statuses: list[str], success: list[bool]) -> int:
    """The control periods whose QP (``qrqp``, alone or inside ``sqpmethod``) failed."""
    return sum(1 for s, ok in zip(statuses, success) if not ok and ("qrqp" in s or "QP" in s))


@dataclass
class Verdict:
    """A run's judgement (:func:`judge`): the figures, and why it diverged (if it did)."""

    figures: dict[str, Any]
    reasons: list[str] = field(default_factory=list)
    """Why the closed loop diverged (empty: it did not)."""
    warnings: list[str] = field(default_factory=list)
    """What the run's figures flag without it having diverged (the plan's miss, QP failures,
    missed deadlines, a loop worse than the open loop within the margin)."""

    @property
    def diverged(self) -> bool:
        return bool(self.reasons)

    @property
    def message(self) -> str:
        return "; ".join(self.reasons)

    def as_dict(self) -> dict[str, Any]:
        """The ``judgement`` key of ``summary.json``."""
        return {"verdict": "diverged" if self.diverged else "ok", "reasons": list(self.reasons),
                "warnings": list(self.warnings), **self.figures,
                "thresholds": {"diverged_error_m": DIVERGED_ERROR_M, "open_loop_margin_m": OPEN_LOOP_MARGIN_M,
                               "plan_miss_tolerance_m": PLAN_MISS_TOLERANCE_M}}


def judge(result) -> Verdict:
    """The judgement of a :class:`gaussopt.control.closed_loop.TrackResult`.

    Figures: ``rms_vs_open_loop`` (closed-loop rms / open-loop rms, below 1 when the
    controller helps), ``final_error_m`` [m], ``time_at_voltage_bound`` (the fraction of the
    closed loop's rows at which a voltage is at the bound), ``qp_failures``,
    ``deadline_misses`` (periods whose wall time exceeds the period: count, p95 and max [s]),
    ``plan_miss_m`` [m] and ``plan_misses_target``.
    """
    closed, opened, log = result.closed, result.open, result.log
    period = result.control.period
    times, misses = log.solve_times(period)
    ratio = closed.rms / opened.rms if opened.rms > 0 else math.nan
    qp = qp_failures(log.status, log.success)
    miss = result.plan_miss_m
    figures = {
        "rms_vs_open_loop": ratio,
        "final_error_m": closed.final,
        "open_loop_final_error_m": opened.final,
        "time_at_voltage_bound": closed.bound_rows / closed.rows if closed.rows else math.nan,
        "qp_failures": qp,
        "deadline_misses": {"count": misses, "periods": len(log), "period_s": period,
                            "p95_s": times["p95"], "max_s": times["max"]},
        "plan_miss_m": miss,
        "plan_misses_target": bool(miss > PLAN_MISS_TOLERANCE_M),
    }
    verdict = Verdict(figures)
    if result.controller != "open_loop" and result.status in ("completed", "diverged") and result.open_status == "completed":
        if closed.final > DIVERGED_ERROR_M:
            verdict.reasons.append(f"the tracking error at the end is {1e3 * closed.final:.4g} mm, more than "
                                   f"{1e3 * DIVERGED_ERROR_M:.4g} mm")
        if closed.rms > opened.rms + OPEN_LOOP_MARGIN_M:
            verdict.reasons.append(f"the rms tracking error {1e3 * closed.rms:.4g} mm is worse than the open "
                                   f"loop's {1e3 * opened.rms:.4g} mm by more than {1e3 * OPEN_LOOP_MARGIN_M:.4g} mm")
        elif closed.rms > opened.rms:
            verdict.warnings.append(f"the rms tracking error {1e3 * closed.rms:.4g} mm is worse than the open "
                                    f"loop's {1e3 * opened.rms:.4g} mm")
    if figures["plan_misses_target"]:
        verdict.warnings.append(plan_miss_warning(miss))
    if qp:
        verdict.warnings.append(f"{qp} of {len(log)} control periods' QPs failed (the last good plan went on)")
    if misses:
        verdict.warnings.append(f"{misses} of {len(log)} control periods took longer than the period "
                                f"({1e3 * period:.4g} ms; p95 {1e3 * times['p95']:.3g} ms, max "
                                f"{1e3 * times['max']:.3g} ms)")
    return verdict


def plan_miss_warning(miss: float) -> str:
    """The one-line warning of a plan that misses its target by ``miss`` [m]."""
    return (f"the plan misses its target by up to {1e3 * miss:.4g} mm (its own nominal trajectory; "
            f"tolerance {1e3 * PLAN_MISS_TOLERANCE_M:.4g} mm): no controller tracking it reaches the target")
