# straight: the default robot from rest with 10 V on both motors for 4 s: a straight run
# along the world x axis (Omega stays 0), V approaching its steady value.
# Units (SI): masses [kg], inertias [kg m^2], lengths [m], gear_ratio [-],
# motor constant c [V s/rad] = [N m/A], resistance [ohm], inductance [H],
# road resistance mu_n [N s/m] and mu_b [N m s], rolling friction delta [m], gravity [m/s^2];
# initial x, y [m], psi [rad], V [m/s], Omega [rad/s], i1, i2 [A];
# voltages: t [s], U1, U2 [V] (piecewise constant: each row holds until the next t);
# simulation: duration, dt [s].
# Wheel 1 is the wheel at y1 = -l (right-hand side); its spin rate is (V + l Omega)/r,
# wheel 2 (y1 = +l, left) spins at (V - l Omega)/r. So U1 > U2 turns left (Omega > 0).

name: straight
robot:
  platform: {mass: 60.0, yaw_inertia: 4.0, com_offset: 0.15, wheelbase: 0.60}
  wheels:   {half_track: 0.25, radius: 0.08, mass: 1.5, spin_inertia: 0.005, yaw_inertia: 0.0}
  motors:   {gear_ratio: 20.0, constant: 0.05, resistance: 1.0, inductance: 0.005}
  resistance: {linear: 5.0, angular: 1.0}   # mu_n [N s/m], mu_b [N m s]
  rolling_friction: 0.001                    # delta [m]
  gravity: 9.81
initial: {x: 0, y: 0, psi: 0, V: 0, Omega: 0, i1: 0, i2: 0}
voltages:
  - {t: 0.0, U1: 10.0, U2: 10.0}
simulation: {duration: 4.0, dt: 0.001}
