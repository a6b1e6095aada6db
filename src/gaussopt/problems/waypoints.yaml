# waypoints: pass through time-stamped waypoints [t, x, y], from rest to rest. The target
# is the C2 cubic spline through them in time, clamped (zero velocity) at both ends; the
# robot starts at rest at the first waypoint facing the way the spline sets off
# (psi = 0.0976 rad, the direction of its initial acceleration).
# Units (SI): t [s], x, y [m], psi [rad], voltages [V], currents [A].

name: waypoints
robot:
  platform: {mass: 60.0, yaw_inertia: 4.0, com_offset: 0.15, wheelbase: 0.60}
  wheels:   {half_track: 0.25, radius: 0.08, mass: 1.5, spin_inertia: 0.005, yaw_inertia: 0.0}
  motors:   {gear_ratio: 20.0, constant: 0.05, resistance: 1.0, inductance: 0.005}
  resistance: {linear: 5.0, angular: 1.0}
  rolling_friction: 0.001
  gravity: 9.81
initial: {x: 0, y: 0, psi: 0.0976, V: 0, Omega: 0, i1: 0, i2: 0}
target:
  waypoints:
    - [0.0, 0.0, 0.0]
    - [4.0, 1.5, 0.3]
    - [8.0, 3.0, 1.5]
    - [12.0, 3.0, 3.5]
    - [16.0, 1.0, 4.0]
optimize:
  intervals: 80
  degree: 3
  scheme: legendre
  voltage_bound: 24.0
  current_bound: 20.0
  weights: {tracking: 100.0, effort: 0.0001}
  final: {V: 0.0, Omega: 0.0}
