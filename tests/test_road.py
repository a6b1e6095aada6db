"""Roads of any length and resolution, each against something independent.

- the generated samples against the dense generators written here (the bumps to the bit,
  the ISO 8608 harmonic sum to rounding), fetched whole or lazily in pieces;
- the quintic spline that reads them against scipy's own interpolating spline, with its
  smoothness (C4) and its pieces independent of the window they are computed in;
- RK4's order on a sampled raised-cosine bump: the quarter-car ODE on the same spline
  integrated by scipy at tight tolerance (the step keeps its fourth order);
- the compiled loop's moving window against the model's one-step Function, step by step
  (bitwise), over a road on which the window moves several times;
- one compiled loop for every road (its inputs do not grow with the road), roads made only
  as far as the robot gets, and the loader's limits.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gaussopt.cli.main import main
from gaussopt.model.calls import BufferedFunction
from gaussopt.model.graph import PIECE, ROAD_WINDOW
from gaussopt.model.loop import LOOP_WINDOW
from gaussopt.problem import InitialState, ProblemError, VoltageSchedule, load_problem, resolve_problem
from gaussopt.problem.specs import ISO8608_GD0, ISO8608_N0, BumpsSpec, Iso8608Spec
from gaussopt.simulation.disturbances import (
    BETA5_SEGMENT, TableRoad, bumps_road, eval_pieces, iso8608_road, quintic_taps,
)
from gaussopt.simulation.simulator import Simulator, initial_vector

interpolate = pytest.importorskip("scipy.interpolate")
integrate = pytest.importorskip("scipy.integrate")


@pytest.fixture(scope="module")
def robot():
    return load_problem(resolve_problem("seed_turn")).robot


def cruise(robot, V):
    """A straight cruise at constant speed V (no rolling friction): i = mu_n V r / (2 n c),
    U = R i + n c V / r (eq. 14 at equilibrium)."""
    n, c, R, r = robot.motors.gear_ratio, robot.motors.constant, robot.motors.resistance, robot.wheels.radius
    i = robot.resistance_linear * V * r / (2 * n * c)
    U = R * i + n * c * V / r
    return InitialState(V=V, i1=i, i2=i), VoltageSchedule((0.0,), (U,), (U,))


# ---- the generated samples -----------------------------------------------------------


def dense_bumps(spec: BumpsSpec, rng) -> tuple[np.ndarray, np.ndarray]:
    """The whole bumps table the direct way: every bump masks the whole grid."""
    starts, amps = [], []
    s0 = spec.spacing_mean if spec.start is None else spec.start
    while s0 + spec.width <= spec.length:
        starts.append(s0)
        amps.append(rng.normal(spec.amplitude_mean, spec.amplitude_std))
        s0 += max(rng.normal(spec.spacing_mean, spec.spacing_std), spec.width)
    ds = spec.width / 10.0
    s = np.arange(0.0, spec.length + 0.5 * ds, ds)
    h = np.zeros_like(s)
    for a, st in zip(amps, starts):
        inside = (s >= st) & (s <= st + spec.width)
        h[inside] += a * 0.5 * (1.0 - np.cos(2.0 * np.pi * (s[inside] - st) / spec.width))
    return s, h


def test_bumps_samples_are_the_dense_table():
    """Each bump touches only its own samples, drawn as the robot gets there: the samples
    are the dense table's to the bit, however they are fetched."""
    spec = BumpsSpec(0.01, 0.003, 0.3, 0.1, 0.05, length=60.0)
    s, h = dense_bumps(spec, np.random.default_rng(11))
    road = bumps_road(spec, np.random.default_rng(11))
    assert road.n_samples == len(s) and road.ds == spec.width / 10
    assert np.array_equal(road.samples(0, road.n_samples), h)
    lazy = bumps_road(spec, np.random.default_rng(11))
    rng = np.random.default_rng(0)
    edges = np.unique(np.concatenate([[0, len(s)], rng.integers(0, len(s), 40)]))
    got = np.concatenate([lazy.samples(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])])
    assert np.array_equal(got, h)
    # constant beyond both ends
    assert np.array_equal(lazy.samples(-5, 0), np.full(5, h[0]))
    assert np.array_equal(lazy.samples(len(s), len(s) + 5), np.full(5, h[-1]))


@pytest.mark.slow
def test_iso8608_samples_are_the_harmonic_sum():
    """The chirp-z evaluation gives the harmonic sum h(s) = sum_i A_i cos(2 pi n_i s + phi_i)
    - h(0), written here term by term, to rounding; over several of its blocks."""
    spec = Iso8608Spec("D", wavelength_min=0.2, wavelength_max=40.0, length=120.0, step=0.005)
    road = iso8608_road(spec, np.random.default_rng(5))
    n = road.n_samples
    assert n == 24001
    # the reference: the same draws, the sum written out
    rng = np.random.default_rng(5)
    n_lo, n_hi = 1 / spec.wavelength_max, 1 / spec.wavelength_min
    bins = int(round((n_hi - n_lo) * spec.length))
    edges = np.linspace(n_lo, n_hi, bins + 1)
    freq = 0.5 * (edges[:-1] + edges[1:])
    amp = np.sqrt(2 * ISO8608_GD0["D"] * ISO8608_N0**2 * (1 / edges[:-1] - 1 / edges[1:]))
    phase = rng.uniform(0, 2 * np.pi, bins)
    s = np.arange(n) * spec.step
    ref = np.zeros(n)
    for k in range(0, bins, 64):
        ref += (amp[k : k + 64, None] * np.cos(2 * np.pi * freq[k : k + 64, None] * s + phase[k : k + 64, None])).sum(0)
    ref -= ref[0]
    got = road.samples(0, n)
    assert got[0] == 0.0
    # rounding of a sum of ~2000 terms (the reference's own is of the same order)
    assert np.abs(got - ref).max() <= 1e-12 * np.sqrt(np.sum(amp**2) / 2) * 1e2
    lazy = iso8608_road(spec, np.random.default_rng(5))
    starts = list(range(0, n, 3001))
    parts = {a: lazy.samples(a, min(a + 3001, n)) for a in reversed(starts)}  # far end first
    assert np.array_equal(np.concatenate([parts[a] for a in starts]), got)


# ---- the quintic spline ----------------------------------------------------------------


def _derivative(piece, t, d):
    return sum(math.factorial(i) / math.factorial(i - d) * piece[1 + i] * t ** (i - d) for i in range(d, 6))


def test_spline_is_scipys_interpolating_quintic():
    """The pieces are the quintic spline through the samples (continued by the end values):
    scipy's make_interp_spline(k=5) on the samples padded far beyond both ends."""
    spec = BumpsSpec(0.01, 0.003, 0.3, 0.1, 0.05, length=3.0)
    road = bumps_road(spec, np.random.default_rng(2))
    n, ds = road.n_samples, road.ds
    pad = 300
    j = np.arange(-pad, n + pad)
    ref = interpolate.make_interp_spline(j * ds, road.samples(-pad, n + pad), k=5)
    s = np.linspace(-0.3, 3.3, 7001)
    scale = np.abs(road.samples(0, n)).max()
    assert np.abs(road.height(s) - ref(s)).max() <= 1e-12 * scale
    assert np.abs(road.slope(s) - ref(s, 1)).max() <= 1e-9 * scale / ds
    # it interpolates the samples, and every piece is the same in any window
    assert np.abs(road.height(np.arange(n) * ds) - road.samples(0, n)).max() <= 1e-15
    w1, w2 = road.window(1.2, 64), road.window(1.3, 512, 0.875)
    k1, k2 = (int(np.searchsorted(w.grid, 1.25, side="right")) - 1 for w in (w1, w2))
    assert np.array_equal(w1.pieces[PIECE * k1 : PIECE * k1 + PIECE], w2.pieces[PIECE * k2 : PIECE * k2 + PIECE])
    assert np.array_equal(w1.piece(1.25), road.pieces_at(np.array([1.25]))[0])


def test_spline_is_C4_and_a_partition_of_unity():
    """Derivatives 0-4 are continuous across the breakpoints (to rounding), the fifth jumps:
    the spline is C4, as RK4's fourth order needs. The B-spline's segment matrix sums to
    (1, 0, ..., 0) (a constant is reproduced) and its inverse filter inverts beta5."""
    assert np.allclose(BETA5_SEGMENT.sum(axis=1), [1, 0, 0, 0, 0, 0], atol=1e-15)
    g = quintic_taps(32)
    conv = np.convolve(g, np.array([1, 26, 66, 26, 1]) / 120.0)
    assert abs(conv[len(conv) // 2] - 1.0) < 1e-14 and np.abs(np.delete(conv, len(conv) // 2)).max() < 1e-11
    road = bumps_road(BumpsSpec(0.01, 0.003, 0.3, 0.1, 0.05, length=5.0), np.random.default_rng(8))
    P = road.pieces(50, 300)
    ds = road.ds
    for d in range(6):
        jump = max(abs(_derivative(P[i], ds, d) - _derivative(P[i + 1], 0.0, d)) for i in range(len(P) - 1))
        size = max(abs(_derivative(P[i], 0.0, d)) for i in range(len(P)))
        if d < 5:
            assert jump <= 1e-12 * size, d
        else:
            assert jump > 1e-3 * size  # not C5: a quintic spline


def test_spline_of_a_bump_is_close_to_the_raised_cosine():
    """Sampled at width/10, the spline stays within 0.5 % of the bump height of the exact
    raised cosine (measured 0.43 %, at the bump's ends where the cosine bump is only C1; the
    linear table was 2.3 % off), and rings less than 1e-4 of it a bump width away."""
    w, A = 0.2, 0.01
    road = bumps_road(BumpsSpec(A, 0.0, 5.0, 0.0, w, length=3.0, start=1.0), np.random.default_rng(0))
    s = np.linspace(0.5, 1.7, 120001)
    exact = np.where((s >= 1.0) & (s <= 1.0 + w), 0.5 * A * (1 - np.cos(2 * np.pi * (s - 1.0) / w)), 0.0)
    assert np.abs(road.height(s) - exact).max() <= 5e-3 * A
    far = (s < 1.0 - w) | (s > 1.0 + 2 * w)
    assert np.abs(road.height(s[far])).max() <= 1e-4 * A


# Observed order of RK4 on the sampled bump: the road is C4, so RK4 keeps its 4 (measured
# 4.01 and 4.01 for dt = 2 -> 1 -> 0.5 ms); less a margin.
SPLINE_ORDER = 3.7


@pytest.mark.slow
def test_quarter_car_keeps_fourth_order_on_a_sampled_bump(robot):
    """eq. 17 at constant speed over one raised-cosine bump, sampled and read through the
    spline: the body's z against m z'' = -c (z - h(V t)) - alpha (z' - V h'(V t)) integrated
    by DOP853 at rtol 1e-12 on scipy's spline of the same samples. The error falls 16-fold
    when dt is halved."""
    rob = dataclasses.replace(robot, rolling_friction=0.0, suspension_stiffness=2.0e5, suspension_damping=2.0e3)
    V, w, A = 1.0, 0.2, 0.005
    road = bumps_road(BumpsSpec(A, 0.0, 5.0, 0.0, w, length=3.0, start=0.5), np.random.default_rng(0))
    pad = 300
    j = np.arange(-pad, road.n_samples + pad)
    spline = interpolate.make_interp_spline(j * road.ds, road.samples(-pad, road.n_samples + pad), k=5)
    m, c, alpha = rob.platform.mass, rob.suspension_stiffness, rob.suspension_damping

    def rhs(t, y):
        return [y[1], (-c * (y[0] - spline(V * t)) - alpha * (y[1] - V * spline(V * t, 1))) / m]

    T = 1.2
    t_ref = np.arange(0, 1201) * 1e-3
    ref = integrate.solve_ivp(rhs, (0, T), [0.0, 0.0], method="DOP853", rtol=1e-12, atol=1e-15,
                              t_eval=t_ref, max_step=1e-3)
    assert ref.success and np.abs(ref.y[0]).max() > 0.8 * A  # the bump really lifts the body
    sim = Simulator(rob, road=road)
    init, sched = cruise(rob, V)
    errors = []
    for dt in (2e-3, 1e-3, 5e-4):
        res = sim.run(init, sched, T, dt)
        assert res.success
        cols = res.columns()
        assert np.allclose(cols["V"], V, rtol=0, atol=1e-12)  # the cruise is exact: s = V t
        every = int(round(1e-3 / dt)) if dt < 1e-3 else 1
        z = cols["z"][::every]
        tz = cols["t"][::every]
        zr = np.interp(tz, t_ref, ref.y[0])
        errors.append(np.abs(z - zr).max())
    order = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(order > SPLINE_ORDER), (errors, order)
    assert errors[1] <= 1e-6 * A, errors  # measured 5.4e-8 of the bump at dt = 1 ms


# ---- the moving windows ------------------------------------------------------------------


@pytest.mark.slow
def test_loop_window_moves_with_the_robot_to_the_bit(robot):
    """A 10 s run over a road sampled every millimetre (the loop's window then covers 4.1 m,
    so it moves as the robot drives about 9 m) equals, state for state, the model's one-step
    Function stepped here with windows of its own (of ROAD_WINDOW pieces, made anew when
    the robot comes within 5 cm of an end)."""
    rob = dataclasses.replace(robot, rolling_friction=0.0, suspension_stiffness=2.0e5, suspension_damping=2.0e3)
    spec = BumpsSpec(0.008, 0.002, 0.25, 0.08, 0.01, length=30.0, start=0.05)
    road = bumps_road(spec, np.random.default_rng(3))
    windows = []
    made = road.window

    def counted(s, n, ahead=0.5):
        if n == LOOP_WINDOW:
            windows.append(s)
        return made(s, n, ahead)

    road.window = counted
    sim = Simulator(rob, road=road)
    sched = VoltageSchedule((0.0,), (12.0,), (12.0,))
    dt, T = 1e-3, 10.0
    res = sim.run(InitialState(), sched, T, dt)
    assert res.success and res.xr[-1, 2] > 8.0
    assert len(windows) >= 3  # the window moved
    step = BufferedFunction(sim.model.step_rolling)
    x, xr = initial_vector(InitialState(), rob), np.zeros(3)
    p = rob.vector()
    sign = np.where(x[8:10] >= 0, 1.0, -1.0)
    w = made(0.0, ROAD_WINDOW)
    for k in range(len(res.t) - 1):
        if not w.lo + 0.05 <= xr[2] < w.hi - 0.05:
            w = made(xr[2], ROAD_WINDOW)
        x, xr, _ = step(x, xr, [12.0, 12.0], p, w.grid, w.pieces, [0, 0], sign, [0, 0, 0], [0, 0, 0], dt,
                        [0, 0], np.zeros(18))
        assert np.array_equal(x + 0.0, res.x[k + 1] + 0.0) and np.array_equal(xr + 0.0, res.xr[k + 1] + 0.0), k


def test_table_windows_are_the_tables_pieces():
    """Windows of a table with more points than a window holds: each window's pieces, where
    it is valid, are the table's linear pieces (checked against np.interp)."""
    rng = np.random.default_rng(1)
    s = np.cumsum(rng.uniform(0.001, 0.01, 3000))
    h = rng.normal(0, 0.01, 3000)
    road = TableRoad(s, h)
    for at in (s[0] - 1.0, s[10], s[1500], s[-2], s[-1] + 2.0):
        w = road.window(at, 256)
        probe = rng.uniform(max(w.lo, s[0] - 2.0), min(w.hi, s[-1] + 2.0), 500)
        got = np.array([eval_pieces(w.piece(v)[None, :], np.array([v]))[0][0] for v in probe])
        assert np.allclose(got, np.interp(probe, s, h), rtol=0, atol=1e-15), at
        assert w.lo <= at < w.hi


@pytest.mark.slow
def test_collinear_table_points_change_nothing(robot):
    """A ramp given by 2 points and by 201 collinear points is the same road: the steps
    split at the (slopeless) kinks give the same motion, to the integrator's rounding."""
    rob = dataclasses.replace(robot, suspension_stiffness=2.0e5, suspension_damping=2.0e3)
    two = TableRoad([0.2, 2.2], [0.0, 0.02])
    many = TableRoad(np.linspace(0.2, 2.2, 201), np.linspace(0.0, 0.02, 201))
    sched = VoltageSchedule((0.0,), (12.0,), (12.0,))
    a = Simulator(rob, road=two).run(InitialState(), sched, 3.0, 1e-3)
    b = Simulator(rob, road=many).run(InitialState(), sched, 3.0, 1e-3)
    assert a.success and b.success and b.xr[-1, 2] > 2.2  # the robot drove over the whole ramp
    assert np.abs(a.xr[:, 0] - b.xr[:, 0]).max() <= 1e-9 * 0.02
    assert np.abs(a.x - b.x).max() <= 1e-9


# ---- size and laziness --------------------------------------------------------------------


def test_one_compiled_loop_for_every_road(robot):
    """A 20 m road sampled every 2 cm and a 100 km one sampled every 0.1 mm share the model
    and the compiled loop: nothing of either road's size is in them."""
    small = bumps_road(BumpsSpec(0.01, 0.003, 1.0, 0.3, 0.2, length=20.0), np.random.default_rng(0))
    big = bumps_road(BumpsSpec(0.01, 0.003, 0.3, 0.1, 0.001, length=1e5), np.random.default_rng(0))
    rob = dataclasses.replace(robot, suspension_stiffness=2.0e5, suspension_damping=2.0e3)
    a, b = Simulator(rob, road=small), Simulator(rob, road=big)
    assert a.model is b.model and a._chunk is b._chunk
    fn = a._chunk.fn
    sizes = [fn.nnz_in(i) for i in range(fn.n_in())]
    assert sizes[-2:] == [LOOP_WINDOW + 1, PIECE * LOOP_WINDOW]
    assert a.model.report_row.nnz_in(a.model.report_row.index_in("piece")) == PIECE


@pytest.mark.slow
def test_roads_are_made_only_as_far_as_the_robot_gets(robot):
    """A 1000 km bumps road and a 300 km ISO 8608 road: a 2 s run draws the bumps of a few
    windows only, and computes a few blocks of the ISO road's samples."""
    rob = dataclasses.replace(robot, suspension_stiffness=2.0e5, suspension_damping=2.0e3)
    bumps = bumps_road(BumpsSpec(0.01, 0.003, 0.3, 0.1, 0.05, length=1e6), np.random.default_rng(0))
    res = Simulator(rob, road=bumps).run(InitialState(), VoltageSchedule((0.0,), (12.0,), (12.0,)), 2.0)
    assert res.success
    assert bumps.source.count < 2000  # of 3.3 million
    iso = iso8608_road(Iso8608Spec("C", length=3e5, step=0.01), np.random.default_rng(0))
    res = Simulator(rob, road=iso).run(InitialState(), VoltageSchedule((0.0,), (12.0,), (12.0,)), 2.0)
    assert res.success
    assert len(iso.source._cache) <= 2  # blocks of 2^20 samples (10 km) each


def test_a_step_longer_than_the_road_window_is_reported(robot):
    """A road sampled every 0.1 mm with dt = 50 ms: a step travels farther than the event
    path's window reaches; the run stops with a message that says so (no wrong numbers)."""
    rob = dataclasses.replace(robot, suspension_stiffness=2.0e5, suspension_damping=2.0e3)
    road = bumps_road(BumpsSpec(0.01, 0.0, 0.3, 0.0, 0.001, length=100.0), np.random.default_rng(0))
    res = Simulator(rob, road=road).run(InitialState(V=1.0), VoltageSchedule((0.0,), (12.0,), (12.0,)), 1.0, 0.05)
    assert not res.success and "reduce dt" in res.message and "road window" in res.message


# ---- the loader ------------------------------------------------------------------------------

ROAD_FILE = """
name: {name}
robot:
  platform: {{mass: 60.0, yaw_inertia: 4.0, com_offset: 0.15, wheelbase: 0.60}}
  wheels:   {{half_track: 0.25, radius: 0.08, mass: 1.5, spin_inertia: 0.005}}
  motors:   {{gear_ratio: 20.0, constant: 0.05, resistance: 1.0, inductance: 0.005}}
voltages:
  - {{t: 0.0, U1: 12.0, U2: 12.0}}
simulation: {{duration: 1.0, dt: 0.001}}
disturbances:
  road:
    suspension: {{stiffness: 2.0e5, damping: 2.0e3}}
{road}
"""


def _road_file(tmp_path, name, road):
    path = tmp_path / f"{name}.yaml"
    path.write_text(ROAD_FILE.format(name=name, road=road), encoding="utf-8")
    return path


@pytest.mark.parametrize("name,road,key,what", [
    ("thin", "    kind: bumps\n    amplitude: {mean: 0.01}\n    spacing: {mean: 0.3}\n    width: 1.0e-6",
     "disturbances.road.width", "a bump width of at least 0.001 m"),
    ("fine", "    kind: iso8608\n    class: C\n    step: 1.0e-5\n    wavelength: {min: 0.001}",
     "disturbances.road.step", "a step of at least 0.0001 m"),
    ("long", "    kind: iso8608\n    class: C\n    length: 1.0e6",
     "disturbances.road.length", "at most 1e+06 harmonics"),
    ("many", "    kind: bumps\n    amplitude: {mean: 0.01}\n    spacing: {mean: 0.001}\n    width: 0.001\n"
     "    length: 1.0e5", "disturbances.road.spacing", "at most 1e+07 bumps"),
])
def test_too_fine_or_too_long_roads_are_refused(tmp_path, capsys, name, road, key, what):
    """One line naming the file, the key and what was expected; exit code 2, no traceback."""
    path = _road_file(tmp_path, name, road)
    with pytest.raises(ProblemError) as err:
        load_problem(path)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(f"{path}: {key}: expected {what}"), msg
    assert main(["validate", str(path)]) == 2
    out = capsys.readouterr()
    assert "Traceback" not in out.err + out.out and key in out.err


def test_a_kilometre_of_finely_sampled_road_is_accepted(tmp_path):
    """The issue's roads: 1 km of bumps sampled every 5 mm, 1 km of ISO 8608 at 1 cm."""
    bumps = _road_file(tmp_path, "km_bumps", "    kind: bumps\n    amplitude: {mean: 0.01, std: 0.003}\n"
                       "    spacing: {mean: 0.3, std: 0.1}\n    width: 0.05\n    length: 1000.0")
    iso = _road_file(tmp_path, "km_iso", "    kind: iso8608\n    class: C\n    step: 0.01\n    length: 1000.0")
    for path in (bumps, iso):
        assert load_problem(path).disturbances.road.profile.length == 1000.0
        assert main(["validate", str(path)]) == 0
