"""Robot parameters: frozen dataclasses with the unit of each field.

The seed's symbols are kept in the formulas (``m1, J1, a, b, l, r, mk, Jy, n, c, R, L,
mu_n, mu_b, delta, g``); the problem files use the long names given in each field's
docstring. Derived quantities (the reduced mass ``m`` and yaw inertia ``J`` of eq. 14,
the static normal loads, the motor constant of eq. 15) are computed here from the bodies
and never hard-coded.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .frozen import frozen


@frozen
class Platform:
    """The platform (body 1) without its driving wheels."""

    mass: float
    """m1 [kg]: platform mass."""
    yaw_inertia: float
    """J1 [kg m^2]: platform yaw inertia about its centre of mass C1."""
    com_offset: float
    """a [m]: distance from A (axle midpoint) to C1, along the heading."""
    wheelbase: float
    """b [m]: distance from A to the front casters' axle."""
    com_lateral: float = 0.0
    """e [m]: lateral offset of C1 from the x1 axis (to the left); 0 for the seed's robot,
    nonzero once an off-centre payload is on board."""


@frozen
class Wheels:
    """The two driving wheels (identical)."""

    half_track: float
    """l [m]: half the distance between the driving wheels."""
    radius: float
    """r [m]: wheel radius."""
    mass: float
    """mk [kg]: mass of one driving wheel."""
    spin_inertia: float
    """Jy [kg m^2]: inertia of one wheel about its axle."""
    yaw_inertia: float = 0.0
    """Jz [kg m^2]: inertia of one wheel about the vertical axis through its centre."""


@frozen
class Motors:
    """The two DC motors (identical), eq. 14-15."""

    gear_ratio: float
    """n [-]: gear ratio, wheel torque = n c i."""
    constant: float
    """c [V s/rad] = [N m/A]: motor constant (given, or from the datasheet by eq. 15)."""
    resistance: float
    """R [ohm]: armature resistance."""
    inductance: float
    """L [H]: armature inductance."""


def motor_constant_from_datasheet(
    starting_torque: float, rated_torque: float, rated_speed: float, rated_voltage: float
) -> float:
    """Motor constant c by eq. 15: ``c = (M1 - M2) U_H / (gamma_H M1)``.

    Parameters
    ----------
    starting_torque : float
        M1 [N m], the stall torque at the rated voltage.
    rated_torque : float
        M2 [N m], the torque at the rated point.
    rated_speed : float
        gamma_H [rad/s], the motor shaft speed at the rated point.
    rated_voltage : float
        U_H [V].

    Returns
    -------
    float
        c [V s/rad].
    """
    return (starting_torque - rated_torque) * rated_voltage / (rated_speed * starting_torque)


@frozen
class Robot:
    """The whole robot of the seed paper: platform, two driving wheels, two DC motors,
    two massless casters, road resistance and rolling friction."""

    platform: Platform
    wheels: Wheels
    motors: Motors
    resistance_linear: float = 0.0
    """mu_n [N s/m]: linear road resistance, force -mu_n V at A."""
    resistance_angular: float = 0.0
    """mu_b [N m s]: angular road resistance, moment -mu_b Omega on the platform."""
    rolling_friction: float = 0.0
    """delta [m]: rolling friction coefficient of eq. 16; |M_fr,k| <= delta N_k."""
    gravity: float = 9.81
    """g [m/s^2]."""
    slip_friction: float = 0.0
    """mu [-]: tyre-road friction coefficient for wheel slip; 0 means rolling without slip
    (the constraints of eq. 2 hold exactly). With mu > 0, |traction_k| <= mu N_k and
    |lateral| <= mu (N1 + N2), and the wheels slide when the demand exceeds them."""
    suspension_stiffness: float = 0.0
    """c of eq. 17 [N/m] (named apart from the motor constant); 0 without a rough road."""
    suspension_damping: float = 0.0
    """alpha of eq. 17 [N s/m]."""
    moving_payload_mass: float = 0.0
    """mp [kg]: a payload carried along a prescribed path on the platform (a body of the
    QP with a rheonomic constraint); 0 for none."""
    moving_payload_yaw_inertia: float = 0.0
    """Jp [kg m^2]: its yaw inertia about its centre."""

    # ---- derived quantities -------------------------------------------------------
    @property
    def m(self) -> float:
        """Reduced translational mass of eq. 14 [kg]: m1 + 2 (Jy + mk r^2) / r^2."""
        w = self.wheels
        return self.platform.mass + 2.0 * (w.spin_inertia + w.mass * w.radius**2) / w.radius**2

    @property
    def J(self) -> float:
        """Reduced yaw inertia about A of eq. 14 [kg m^2]:
        J1 + m1 a^2 + 2 (Jy + mk r^2) l^2 / r^2 + 2 Jz."""
        p, w = self.platform, self.wheels
        return (
            p.yaw_inertia
            + p.mass * p.com_offset**2
            + 2.0 * (w.spin_inertia + w.mass * w.radius**2) * w.half_track**2 / w.radius**2
            + 2.0 * w.yaw_inertia
        )

    @property
    def electrical_time_constant(self) -> float:
        """L/R [s]."""
        return self.motors.inductance / self.motors.resistance

    def static_loads(self) -> tuple[float, float, float]:
        """Static normal loads [N]: (N1, N2, N_casters). See :func:`static_loads`."""
        return tuple(float(v) for v in static_loads(self.vector()))

    def friction_bounds(self) -> np.ndarray:
        """delta N_k [N m] for k = 1, 2 under the static loads (eq. 16)."""
        n1, n2, _ = self.static_loads()
        return self.rolling_friction * np.array([n1, n2])

    def vector(self) -> np.ndarray:
        """The parameter vector p fed to the CasADi Functions, in the order of
        :data:`PARAM_NAMES`."""
        p, w, mo = self.platform, self.wheels, self.motors
        return np.array(
            [
                p.mass, p.yaw_inertia, p.com_offset, p.wheelbase,
                w.half_track, w.radius, w.mass, w.spin_inertia, w.yaw_inertia,
                mo.gear_ratio, mo.constant, mo.resistance, mo.inductance,
                self.resistance_linear, self.resistance_angular,
                self.rolling_friction, self.gravity,
                p.com_lateral, self.slip_friction,
                self.suspension_stiffness, self.suspension_damping,
                self.moving_payload_mass, self.moving_payload_yaw_inertia,
            ],
            dtype=float,
        )


PARAM_NAMES = (
    "m1", "J1", "a", "b", "l", "r", "mk", "Jy", "Jz",
    "n", "c", "R", "L", "mu_n", "mu_b", "delta", "g",
    "e", "mu", "ks", "cs", "mp", "Jp",
)
"""Order of the entries of :meth:`Robot.vector`."""


def static_loads(p, payload_at=None):
    """Static normal loads (N1, N2, N_casters) [N] from a parameter vector (numbers or CasADi
    symbols alike: the same formula serves the loader and the model).

    The platform's weight m1 g acts at C1 = (a, e) in the platform frame, a moving
    payload's weight mp g at ``payload_at`` (x1, y1) from A (None: no moving payload). The driving axle and the
    casters' axle (b ahead) share each weight by the lever rule along x1: the casters carry
    m g x / b. Each axle's share is split between its left and right by the lever rule
    along y1 over the track 2 l: wheel 1 (at y1 = -l) carries (l - y) / (2 l) of it, wheel 2
    (at +l) the rest. Each wheel also carries its own weight mk g.
    """
    m1, a, b, l, mk, g, e, mp = (
        p[PARAM_NAMES.index(k)] for k in ("m1", "a", "b", "l", "mk", "g", "e", "mp")
    )
    casters = m1 * g * a / b
    axle1 = m1 * g * (b - a) / b
    n1 = axle1 * (l - e) / (2 * l) + mk * g
    n2 = axle1 * (l + e) / (2 * l) + mk * g
    if payload_at is not None:  # a model with a moving payload
        px, py = payload_at
        casters = casters + mp * g * px / b
        axlep = mp * g * (b - px) / b
        n1 = n1 + axlep * (l - py) / (2 * l)
        n2 = n2 + axlep * (l + py) / (2 * l)
    return n1, n2, casters


def default_robot() -> Robot:
    """The default robot of the seed's reading notes (SI units)."""
    return Robot(
        platform=Platform(mass=60.0, yaw_inertia=4.0, com_offset=0.15, wheelbase=0.60),
        wheels=Wheels(half_track=0.25, radius=0.08, mass=1.5, spin_inertia=0.005, yaw_inertia=0.0),
        motors=Motors(gear_ratio=20.0, constant=0.05, resistance=1.0, inductance=0.005),
        resistance_linear=5.0,
        resistance_angular=1.0,
        rolling_friction=0.001,
        gravity=9.81,
    )


def with_payload(robot: Robot, spec) -> Robot:
    """The robot with a payload fixed on the platform: the platform's mass, centre of
    mass (a, e) and yaw inertia about the new centre of mass (parallel-axis theorem).

    ``spec`` is a :class:`gaussopt.problem.specs.PayloadSpec` (its ``mass`` [kg],
    ``position`` (x1, y1) [m] from A and ``yaw_inertia`` [kg m^2])."""
    p = robot.platform
    m = p.mass + spec.mass
    px, py = spec.position
    a = (p.mass * p.com_offset + spec.mass * px) / m
    e = (p.mass * p.com_lateral + spec.mass * py) / m
    J = (
        p.yaw_inertia + p.mass * ((p.com_offset - a) ** 2 + (p.com_lateral - e) ** 2)
        + spec.yaw_inertia + spec.mass * ((px - a) ** 2 + (py - e) ** 2)
    )
    return replace(robot, platform=replace(p, mass=m, com_offset=a, com_lateral=e, yaw_inertia=J))


def check_platform(platform: Platform, half_track: float) -> str | None:
    """Why a platform (with payload) would tip, or None if it stands."""
    if not (0.0 <= platform.com_offset < platform.wheelbase):
        return f"the centre of mass lands at x1 = {platform.com_offset:.4g} m, outside [0, wheelbase)"
    if abs(platform.com_lateral) >= half_track:
        return f"the centre of mass lands at y1 = {platform.com_lateral:.4g} m, outside the track"
    return None


# ---- the numeric robot keys of a problem file ---------------------------------------------

SECTIONS = ("platform", "wheels", "motors")
"""The robot's sub-sections (fields of :class:`Robot` that are dataclasses)."""


def robot_field(key: str) -> tuple[str | None, str]:
    """Where a numeric robot key of a problem file lives in :class:`Robot`: (sub-section or
    None, field). ``robot.platform.mass`` is ``("platform", "mass")``,
    ``robot.resistance.linear`` is ``(None, "resistance_linear")`` and
    ``robot.rolling_friction`` is ``(None, "rolling_friction")``."""
    rest = key[len("robot."):] if key.startswith("robot.") else key
    head, _, leaf = rest.partition(".")
    if head in SECTIONS and leaf:
        return head, leaf
    return None, rest.replace(".", "_")


def robot_value(robot: Robot, key: str) -> float:
    """The value of a numeric robot key (e.g. ``robot.motors.constant``) in ``robot``."""
    section, name = robot_field(key)
    return float(getattr(getattr(robot, section) if section else robot, name))


def robot_with(robot: Robot, values: dict[str, float]) -> Robot:
    """``robot`` with some numeric keys (e.g. ``robot.motors.constant``) replaced."""
    changes: dict[str | None, dict[str, float]] = {None: {}, **{s: {} for s in SECTIONS}}
    for key, v in values.items():
        section, name = robot_field(key)
        changes[section][name] = float(v)
    subs = {s: replace(getattr(robot, s), **changes[s]) for s in SECTIONS}
    return replace(robot, **subs, **changes[None])
