# free_timing: drive along a geometric path (waypoints without times) from rest to rest
# in the least time, tracking the path closely. The solver chooses the progress s(t)
# along the path (s(0) = 0, s(T) = 1, ds/dt >= 0) and the final time T; the objective
# weighs the final time against the tracking error and the voltage effort.
# The path is a C2 cubic spline through the points, parametrised by chord length, that
# leaves the first point towards the second (heading 0).
# Units (SI): lengths [m], times [s], angles [rad], voltages [V], currents [A].

name: free_timing
robot:
  platform: {mass: 60.0, yaw_inertia: 4.0, com_offset: 0.15, wheelbase: 0.60}
  wheels:   {half_track: 0.25, radius: 0.08, mass: 1.5, spin_inertia: 0.005, yaw_inertia: 0.0}
  motors:   {gear_ratio: 20.0, constant: 0.05, resistance: 1.0, inductance: 0.005}
  resistance: {linear: 5.0, angular: 1.0}
  rolling_friction: 0.001
  gravity: 9.81
initial: {x: 0, y: 0, psi: 0, V: 0, Omega: 0, i1: 0, i2: 0}
target:
  timing: free
  waypoints: [[0.0, 0.0], [2.0, 0.0], [3.2, 0.8], [3.5, 2.2], [2.5, 3.2], [1.0, 3.2]]
  duration: 16.0          # first guess of the final time [s]
  max_duration: 60.0
optimize:
  intervals: 60
  degree: 3
  scheme: legendre
  voltage_bound: 12.0
  current_bound: 10.0
  weights: {tracking: 1000.0, effort: 0.0001, final_time: 1.0}
  final: {V: 0.0, Omega: 0.0}
