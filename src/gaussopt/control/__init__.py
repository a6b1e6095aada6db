"""The closed-loop stage: controllers that re-plan from the measured state, judged in the
exact simulator under the problem's random disturbances (``gaussopt track``).

- :mod:`.plan`: the plan (the optimize solve for the nominal robot, or a previous folder),
  its nominal trajectory and reference, and the controller's model;
- :mod:`.mpc`: :class:`MPC`, a short-horizon collocation on the same graph as optimize;
- :mod:`.lqr`: :class:`LQR`, a time-varying LQR about the plan;
- :mod:`.closed_loop`: :class:`Tracker` (build once, run per seed), :class:`TrackResult`;
- :mod:`.judgement`: how a run judges itself (its error against the open loop's, the time
  at the voltage bound, QP failures, missed deadlines, divergence, a plan that misses its
  target);
- :mod:`.ensemble`: closed-loop runs over many seeded realisations.
"""

from .closed_loop import Tracker, TrackResult, track

__all__ = ["TrackResult", "Tracker", "track"]
