"""Friction events of the event path: where in a step a rolling wheel stops, a held wheel
breaks away, a contact starts or stops sliding, or the robot crosses a kink of a road table
(located by root finding), and what the friction state is after it (decided by the conic QP
of the step with the friction bounds).

:class:`FrictionEvents` holds the methods; a run's state (:class:`gaussopt.simulation.
stepping.RunState`) has them, with the pieces they read (the steps, loads, bounds and
forces at a state). :class:`Recall` is the memo of one step's searches.
"""

from __future__ import annotations

import math

import numpy as np

from ..model.graph import NPOWER
from ..model.qp import QPError
from .result import Event

MAX_EVENTS_PER_STEP = 50
"""More events than this in one step stop the run (stick-slip chatter)."""


class SimulationError(RuntimeError):
    """The simulation stopped: the message says when, which quantity and the likely cause."""


HOLD_MARGIN = 1e-6
""":meth:`FrictionEvents.decide` holds every candidate without the conic QP when the forces
that would hold them are all within this fraction inside their bounds (the QP's own test is
1e-9 inside: the two cannot decide apart by rounding)."""

MAX_SPLITS = 6
"""How many times the event path halves a step in which the step QP fails at an event
(its active-set solver at its iteration limit, as a step too coarse for fast friction
dynamics can bring about): a step of dt may end as 2^6 = 64 parts of dt / 64, each with its
events located exactly, before the run stops. A step whose QPs succeed is never split.
Stick-slip chatter, more than :data:`MAX_EVENTS_PER_STEP` events in a step, is not split:
halving the step resolves the events but not the physics (the energy balance then misses)."""

ELEMENTS = ("spin1", "spin2", "long1", "long2", "lat")
"""Friction elements: the wheels' rolling friction (eq. 16), then, with wheel slip, the
contacts' longitudinal (wheels 1, 2) and lateral (axle) friction."""


class FrictionEvents:
    """The event path's decisions and searches, for a run's state that provides
    ``has_friction``, ``slip_model``, ``p``, ``qp``, ``_table``, ``_lock``, ``loads``,
    ``_bounds``, ``_forces``, ``_holding``, ``_velocities``, ``rp``, ``_lock_piece``,
    ``_step_energy``, ``_step_window``, ``_piece``, ``_hold_element`` and ``road``."""

    def decide(self, x, xr, mode, forced=(), t: float = 0.0):
        """Friction state of the elements that can change it here, from the conic QP.

        Candidates are the wheels whose spin rate is exactly zero and, with wheel slip, the
        contacts that do not slide (and not those in ``forced``, indices whose state the
        caller fixes). A candidate stays held if the force that holds it is inside its
        bound, and otherwise moves in the direction in which the bounded friction lets it.
        """
        held, sg = (np.array(m, dtype=float) for m in mode)
        if not self.has_friction and not self.slip_model:
            return held, sg
        cand = np.zeros(5, dtype=bool)
        if self.has_friction:
            cand[:2] = [x[8 + k] == 0.0 and k not in forced for k in range(2)]
        if self.slip_model:
            cand[2:] = [(held[2 + j] == 1.0 or False) and (2 + j) not in forced for j in range(3)]
        if not cand.any():
            return held, sg
        N = self.loads(x, xr, t)
        bound = self._bounds(x, xr, t, N)
        # every candidate held: the KKT solve of that state gives the forces that hold
        # them; all well inside their bounds, that state is the conic QP's solution (its
        # optimality conditions hold, and a margin far above rounding keeps the decision
        # the QP's), and the QP is not needed
        trial = held.copy()
        trial[cand] = 1.0
        holding = self._forces(x, xr, (trial, sg), t, N)
        if all(abs(holding[e]) < bound[e] * (1.0 - HOLD_MARGIN) for e in np.flatnonzero(cand)):
            return trial, sg
        contacts = (held[2:] == 1.0) if self.slip_model else None
        sol = self.qp.conic(
            x, self.p, N, cand[:2], sg[:2],
            contacts=contacts, slip=(1 - held[2:]) if self.slip_model else None, vs=sg[2:],
            rp=self.rp(t),
        )
        force = np.concatenate([sol.lam_f, sol.lam[6:]])
        for e in np.flatnonzero(cand):
            if abs(force[e]) < bound[e] * (1.0 - 1e-9):
                held[e] = 1.0
            else:
                held[e] = 0.0
                sg[e] = -math.copysign(1.0, force[e])
        return held, sg

    def _event_value(self, kind, e, x, xr, mode, t, holding=None):
        """Signed event function: positive before the event, negative after (``holding``:
        the state's :meth:`_holding`, if known)."""
        if kind == "kink":  # e = (the kink's distance, +1 crossing it forward, -1 backward)
            return e[1] * (e[0] - xr[2])
        if kind == "stop":
            return mode[1][e] * self._velocities(x)[e]
        bound, force = self._holding(x, xr, mode, t) if holding is None else holding
        return bound[e] - abs(force[e])

    def _locate(self, kind, e, h, recall: "Recall"):
        """Step length in (0, h] at which the event function of (kind, e) crosses zero
        (Illinois), along the steps of ``recall`` (:class:`Recall`: the step's start and
        what the searches of the same step computed so far)."""
        a, b = 0.0, h
        fa = recall.value(kind, e, 0.0)
        fb = recall.value(kind, e, h)
        if fa <= 0.0:
            return 0.0
        side = 0
        for _ in range(100):
            c = (a * fb - b * fa) / (fb - fa) if fb != fa else 0.5 * (a + b)
            if not (a < c < b):
                c = 0.5 * (a + b)
            fc = recall.value(kind, e, c)
            if fc > 0.0:
                a, fa = c, fc
                if side == 1:
                    fb *= 0.5
                side = 1
            else:
                b, fb = c, fc
                if side == -1:
                    fa *= 0.5
                side = -1
            if b - a <= 1e-15 * max(h, 1e-300) + 1e-18 or fc == 0.0:
                break
        return b

    def _pending(self, x, xn, xrn, mode, t):
        """Events that happen within the step x -> xn (and xr -> xrn)."""
        held, sg = mode
        out = []
        if self._lock is not None:  # a table: the step left its piece through a kink
            lo, hi = self._table.piece_range(self._lock)
            if xrn[2] > hi:
                out.append(("kink", (hi, 1)))
            elif xrn[2] < lo:
                out.append(("kink", (lo, -1)))
        active = np.zeros(5, dtype=bool)
        active[:2] = self.has_friction
        active[2:] = self.slip_model
        if not active.any():
            return out
        v0, v1 = self._velocities(x), self._velocities(xn)
        force = None
        for e in np.flatnonzero(active):
            if held[e] == 0.0:
                if sg[e] * v1[e] <= 0.0 and v1[e] != v0[e]:
                    out.append(("stop", e))
            else:
                if force is None:
                    bound, force = self._holding(xn, xrn, mode, t)
                if abs(force[e]) > bound[e]:
                    out.append(("break", e))
        return out

    def _hold_element(self, x, mode, e, t):
        """Set an element's velocity to exactly zero (projection with it held)."""
        held = mode[0].copy()
        held[e] = 1.0
        return self._ev.project_slip(x, self.p, held[:2], 1 - held[2:], self.rp(t))[0]

    def advance(self, x, xr, U, h, mode, t0, events, splits: int = MAX_SPLITS):
        """Integrate over [t0, t0 + h], splitting at friction events and at the kinks of a
        road table. ``U`` is the pair (voltages at t0 (2,), their slope (2,)) [V, V/s]: the
        voltages are linear in t here.

        Where the step QP fails at an event of the interval, the interval is taken as two
        halves, each the same way, at most ``splits`` times deep (:data:`MAX_SPLITS`); the
        events of the failed attempt are dropped.

        Returns the new (x, xr, mode) and the energies (5,) [J] of
        :attr:`gaussopt.model.Model.power_slip` over the interval."""
        mark = len(events)
        try:
            return self._advance(x, xr, U, h, mode, t0, events)
        except QPError as exc:
            if splits <= 0:
                raise
            failed = exc
        finally:
            self._lock = None
        del events[mark:]
        half = 0.5 * h
        try:
            x1, xr1, mode1, e1 = self.advance(x, xr, U, half, mode, t0, events, splits - 1)
            x2, xr2, mode2, e2 = self.advance(x1, xr1, (U[0] + half * U[1], U[1]), half, mode1, t0 + half, events,
                                              splits - 1)
        except QPError as exc:
            if splits < MAX_SPLITS:
                raise
            raise type(exc)(f"{failed} (and again with the step split into {2 ** MAX_SPLITS} parts of "
                            f"{h / 2 ** MAX_SPLITS:.3g} s)") from None
        return x2, xr2, mode2, e1 + e2

    def _advance(self, x, xr, U, h, mode, t0, events):
        remaining = h
        t = t0
        energy = np.zeros(NPOWER)
        direction = None  # the side of a table's kink to go on with (None: from V)
        for _ in range(MAX_EVENTS_PER_STEP):
            if self._table is not None:
                self._lock_piece(x, xr, direction)
            xn, xrn, dE = self._step_energy(x, xr, U, mode, remaining, t)
            pending = self._pending(x, xn, xrn, mode, t + remaining)
            if not pending:
                return xn, xrn, mode, energy + dE
            recall = Recall(self, x, xr, U, mode, t)
            recall.seed(remaining, xn, xrn)
            located = [(self._locate(kind, e, remaining, recall), kind, e) for kind, e in pending]
            h_ev, kind, e = min(located)
            if h_ev > 0.0:
                x, xr, dE = self._step_energy(x, xr, U, mode, h_ev, t)
                energy += dE
                U = (U[0] + h_ev * U[1], U[1])
            remaining -= h_ev
            t += h_ev
            if kind == "kink":  # on at the kink, on the piece beyond it
                direction = e[1]
                if remaining <= 0.0:
                    return x, xr, mode, energy
                continue
            direction = None
            before = (mode[0].copy(), mode[1].copy())
            if kind == "stop":
                x = self._hold_element(x, mode, e, t)  # its velocity := 0
                held = mode[0].copy()
                held[e] = 1.0  # a candidate to stay held: the conic QP decides
                mode = self.decide(x, xr, (held, mode[1].copy()), t=t)
            else:
                held, sg = mode[0].copy(), mode[1].copy()
                force = self._forces(x, xr, mode, t)[e]
                held[e] = 0.0
                sg[e] = -math.copysign(1.0, force)
                mode = self.decide(x, xr, (held, sg), forced=(e,), t=t)
            events.extend(transitions(t, before, mode, stopped=e if kind == "stop" else None))
            if remaining <= 0.0:
                return x, xr, mode, energy
        raise SimulationError(
            f"t = {t0:.6g} s: more than {MAX_EVENTS_PER_STEP} events in one step "
            "(friction: stick-slip chatter; or kinks of a road table); reduce dt"
        )


class Recall:
    """What the event searches of one step of the event path (:meth:`FrictionEvents._locate`)
    computed, by step length c from the step's start (x0, xr0) at t0: the state after the
    step of length c, and the friction bounds and forces there.

    Several events pending in one step search along the same steps when their event
    functions agree (both wheels of a symmetric robot break away from rest at the same
    instant): the second search then costs no call. A result is reused only if everything
    its calls read is the same: the step's road window (the same object), the state (the
    same bits) and the road piece under it (the same bits); so the numbers are those of
    the searches computed one by one."""

    def __init__(self, sim: FrictionEvents, x0, xr0, U, mode, t0: float):
        self.sim, self.x0, self.xr0, self.U, self.mode, self.t0 = sim, x0, xr0, U, mode, t0
        self._steps: dict[float, tuple] = {}
        self._values: dict[float, tuple] = {}

    def _window(self):
        sim = self.sim
        return None if sim.road is None else sim._step_window(self.x0, self.xr0)

    def seed(self, c: float, x, xr) -> None:
        """The step of length c, taken already (its window: the one in use now)."""
        self._steps[c] = (self._window(), x, xr)

    def state(self, c: float):
        """(x, xr) after a step of length c (the start itself for c = 0)."""
        if c == 0.0:
            return self.x0, self.xr0
        win = self._window()
        hit = self._steps.get(c)
        if hit is not None and hit[0] is win:
            return hit[1], hit[2]
        x, xr = self.sim._step(self.x0, self.xr0, self.U, self.mode, c, self.t0)
        self._steps[c] = (win, x, xr)
        return x, xr

    def value(self, kind, e, c: float) -> float:
        """The event function of (kind, e) after a step of length c
        (:meth:`FrictionEvents._event_value`)."""
        sim, t = self.sim, self.t0 + c
        x, xr = self.state(c)
        if kind != "break":
            return sim._event_value(kind, e, x, xr, self.mode, t)
        piece = sim._piece(xr[2]).tobytes() if sim.road is not None else b""
        key = (x.tobytes(), xr.tobytes(), piece)
        hit = self._values.get(c)
        if hit is None or hit[0] != key:
            hit = (key, sim._holding(x, xr, self.mode, t))
            self._values[c] = hit
        return sim._event_value(kind, e, x, xr, self.mode, t, hit[1])


def transitions(t, before, after, stopped=None):
    """The friction-state changes between two (held, sign) pairs, as events."""
    out = []
    for e in range(5):
        (hb, sb), (ha, sa) = (before[0][e], before[1][e]), (after[0][e], after[1][e])
        wheel = (1, 2, 1, 2, 0)[e]
        element = ("spin", "spin", "long", "long", "lat")[e]
        if hb == 0.0 and ha == 1.0:
            out.append(Event(t, wheel, "stick", element))
        elif hb == 1.0 and ha == 0.0:
            out.append(Event(t, wheel, "breakaway", element))
        elif ha == 0.0 and sa != sb:
            out.append(Event(t, wheel, "reverse", element))
        elif e == stopped:
            out.append(Event(t, wheel, "roll", element))
    return out
