"""What is rounding rather than a signal: the level below which a reaction of a robot is
zero to rounding, for the figures, tables and reports of runs and ensembles alike."""

from __future__ import annotations

from ..problem.robot import Robot

ROUNDING = 1e-9
"""A force smaller than ROUNDING times the robot's weight (a moment smaller than ROUNDING
times weight x half track) is rounding, not a signal (:func:`rounding_levels`). The
multipliers of the step QP carry errors of about 1e-16 of the forces in it (a lateral force
of 2.5e-14 N on a straight run of the shipped robot, which weighs 618 N); anything physical
is far above 6e-7 N."""


def rounding_levels(robot: Robot) -> dict[str, float]:
    """The level below which a reaction is rounding (:data:`ROUNDING` times the weight
    (m1 + 2 mk) g [N], and times the half track l for a moment [N m]), per quantity."""
    force = ROUNDING * float(sum(robot.static_loads()))
    levels = {q: force for q in ("F_lat", "R12", "N1", "N2", "F_susp")}
    levels["M12"] = force * robot.wheels.half_track
    return levels
