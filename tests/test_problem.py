"""Problem files: the shipped ones load, and every malformed file gives a one-line
ProblemError naming the file and the key path."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gaussopt.problem.robot import default_robot
from gaussopt.problem import (
    InitialState, Problem, ProblemError, SimulationSettings, VoltageSchedule, default_problem_path, describe, load_problem, parse_problem, resolve_problem, shipped_problems,
)

SHIPPED = ("seed_turn", "straight", "stop_reverse", "stick_breakaway")


# ---- helpers ---------------------------------------------------------------------------


def seed_mapping() -> dict[str, Any]:
    with open(default_problem_path(), encoding="utf-8") as fh:
        return yaml.safe_load(fh)


def write(tmp_path: Path, data: Any, name: str = "case.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return p


def write_text(tmp_path: Path, text: str, name: str = "case.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def expect_error(path: Path, *fragments: str) -> str:
    """Load ``path``, expect a ProblemError naming the file and each fragment, one line."""
    with pytest.raises(ProblemError) as info:
        load_problem(path)
    msg = str(info.value)
    assert len(msg.splitlines()) == 1, msg
    assert "\n" not in msg and "\r" not in msg
    assert str(path) in msg, msg
    assert "Traceback" not in msg
    for frag in fragments:
        assert frag in msg, f"{frag!r} not in {msg!r}"
    return msg


def mutated(tmp_path: Path, edit, name: str = "case.yaml") -> Path:
    data = seed_mapping()
    edit(data)
    return write(tmp_path, data, name)


# ---- shipped problems ------------------------------------------------------------------


def test_shipped_list_and_default():
    names = sorted(p.stem for p in shipped_problems())
    assert set(SHIPPED) <= set(names)  # the core problems (others come with later features)
    assert default_problem_path().name == "seed_turn.yaml"
    assert default_problem_path().is_file()


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_problem_loads(name):
    prob = load_problem(resolve_problem(name))
    assert isinstance(prob, Problem)
    assert prob.name == name
    assert prob.robot == default_robot()
    assert isinstance(prob.voltages, VoltageSchedule)
    assert isinstance(prob.simulation, SimulationSettings)
    assert prob.initial == InitialState()
    assert prob.voltages.times[0] == 0.0
    assert all(b > a for a, b in zip(prob.voltages.times, prob.voltages.times[1:]))
    assert isinstance(prob.raw, dict) and "robot" in prob.raw
    d = describe(prob)
    assert d["steps"] == round(prob.simulation.duration / prob.simulation.dt)


def test_seed_turn_is_the_seed_scenario():
    prob = load_problem(default_problem_path())
    assert prob.robot == default_robot()
    assert prob.source == str(default_problem_path())
    assert prob.voltages.at(0.0) == (12.0, 12.0)
    assert prob.voltages.at(1.0) == (12.0, 12.0)
    assert prob.voltages.at(2.0) == (12.0, 6.0)
    assert prob.voltages.at(4.9) == (12.0, 6.0)
    assert prob.voltages.times == (0.0, 2.0)
    assert prob.simulation == SimulationSettings(duration=5.0, dt=0.001)


def test_other_shipped_schedules():
    st_ = load_problem(resolve_problem("straight"))
    assert st_.voltages.at(3.9) == (10.0, 10.0) and st_.simulation.duration == 4.0
    sr = load_problem(resolve_problem("stop_reverse"))
    assert [sr.voltages.at(t) for t in (1.0, 2.2, 3.0, 5.0)] == [
        (12.0, 12.0), (0.0, 0.0), (-12.0, -12.0), (-12.0, -6.0)
    ]
    assert sr.simulation.duration == 6.0
    sb = load_problem(resolve_problem("stick_breakaway"))
    assert [sb.voltages.at(t) for t in (0.5, 1.5, 2.5)] == [(0.2, 0.2), (0.3, 0.2), (0.3, 0.3)]
    assert sb.simulation == SimulationSettings(duration=3.0, dt=0.001)


def test_breakaway_voltage_of_stick_problem():
    d = describe(load_problem(resolve_problem("stick_breakaway")))
    # N_k by hand: half of (platform weight on the axle + both wheels' weight)
    m1, a, b, mk, g = 60.0, 0.15, 0.60, 1.5, 9.81
    n_k = 0.5 * (m1 * g * (b - a) / b + 2 * mk * g)
    assert n_k == pytest.approx(235.44)
    assert d["N1"] == pytest.approx(n_k) and d["N2"] == pytest.approx(n_k)
    assert d["N_casters"] == pytest.approx(m1 * g * a / b)
    assert d["friction_bound_1"] == pytest.approx(0.001 * n_k)
    u_break = 1.0 * 0.001 * n_k / (20.0 * 0.05)
    assert d["breakaway_voltage_1"] == pytest.approx(u_break)
    assert d["breakaway_voltage_1"] == pytest.approx(0.2354, abs=1e-4)
    # the schedule straddles it: 0.2 below, 0.3 above
    assert 0.2 < u_break < 0.3


def test_describe_derived_quantities():
    d = describe(load_problem(default_problem_path()))
    r = default_robot()
    assert d["m"] == pytest.approx(60 + 2 * (0.005 + 1.5 * 0.08**2) / 0.08**2)
    assert d["J"] == pytest.approx(
        4.0 + 60 * 0.15**2 + 2 * (0.005 + 1.5 * 0.08**2) * 0.25**2 / 0.08**2
    )
    assert d["m"] == pytest.approx(r.m) and d["J"] == pytest.approx(r.J)
    assert d["c"] == 0.05 and d["c_from_datasheet"] is False
    assert d["electrical_time_constant"] == pytest.approx(0.005)
    assert d["steps"] == 5000
    assert d["voltage_segments"] == 2


# ---- resolve_problem -------------------------------------------------------------------


def test_resolve_problem(tmp_path, monkeypatch):
    assert resolve_problem(None) == default_problem_path()
    assert resolve_problem("seed_turn") == default_problem_path()
    assert resolve_problem("seed_turn.yaml") == default_problem_path()
    own = write(tmp_path, seed_mapping(), "mine.yaml")
    assert resolve_problem(str(own)) == own
    # an existing file of a shipped name in the working directory wins
    monkeypatch.chdir(tmp_path)
    write(tmp_path, seed_mapping(), "straight.yaml")
    assert resolve_problem("straight.yaml") == Path("straight.yaml")
    with pytest.raises(ProblemError) as info:
        resolve_problem("no_such_problem")
    msg = str(info.value)
    assert "no_such_problem" in msg and "seed_turn" in msg and len(msg.splitlines()) == 1
    with pytest.raises(ProblemError):
        resolve_problem("some/dir/seed_turn.yaml")


# ---- optional sections and defaults ----------------------------------------------------


def test_defaults_and_integers(tmp_path):
    data = seed_mapping()
    del data["name"]
    del data["initial"]
    del data["robot"]["resistance"]
    del data["robot"]["rolling_friction"]
    del data["robot"]["gravity"]
    del data["robot"]["wheels"]["yaw_inertia"]
    del data["simulation"]["dt"]
    data["robot"]["platform"]["mass"] = 60  # int accepted
    prob = load_problem(write(tmp_path, data, "my_case.yaml"))
    assert prob.name == "my_case"
    assert prob.initial == InitialState()
    r = prob.robot
    assert r.resistance_linear == 0.0 and r.resistance_angular == 0.0
    assert r.rolling_friction == 0.0 and r.gravity == 9.81
    assert r.wheels.yaw_inertia == 0.0
    assert isinstance(r.platform.mass, float) and r.platform.mass == 60.0
    assert prob.simulation.dt == 0.001


def test_partial_resistance_and_initial(tmp_path):
    data = seed_mapping()
    data["robot"]["resistance"] = {"angular": 2.0}
    data["initial"] = {"psi": 1.5, "phi2": 0.25, "V": -1}
    data["robot"]["gravity"] = 0
    prob = load_problem(write(tmp_path, data))
    assert prob.robot.resistance_linear == 0.0 and prob.robot.resistance_angular == 2.0
    assert prob.initial == InitialState(psi=1.5, phi2=0.25, V=-1.0)
    assert prob.robot.gravity == 0.0


def test_no_voltages_no_simulation(tmp_path):
    data = seed_mapping()
    del data["voltages"]
    del data["simulation"]
    prob = load_problem(write(tmp_path, data))
    assert prob.voltages is None and prob.simulation is None
    assert describe(prob)["steps"] is None


def test_parse_problem_from_mapping():
    prob = parse_problem(seed_mapping(), "inline.yaml")
    assert prob.robot == default_robot() and prob.name == "seed_turn"
    assert prob.source == "inline.yaml"
    with pytest.raises(ProblemError, match=r"^inline\.yaml: "):
        parse_problem([1, 2], "inline.yaml")


# ---- datasheet: eq. 15 -----------------------------------------------------------------


def test_datasheet_gives_eq15(tmp_path):
    M1, M2, gamma_H, U_H = 2.0, 0.5, 300.0, 24.0
    data = seed_mapping()
    del data["robot"]["motors"]["constant"]
    data["robot"]["motors"]["datasheet"] = {
        "starting_torque": M1, "rated_torque": M2, "rated_speed": gamma_H, "rated_voltage": U_H,
    }
    prob = load_problem(write(tmp_path, data))
    expected_c = (M1 - M2) * U_H / (gamma_H * M1)  # eq. 15, coded here independently
    assert expected_c == pytest.approx(0.06)
    assert prob.robot.motors.constant == pytest.approx(expected_c, rel=1e-15)
    assert describe(prob)["c_from_datasheet"] is True


def test_datasheet_errors(tmp_path):
    def ds(**over):
        d = {"starting_torque": 2.0, "rated_torque": 0.5, "rated_speed": 300.0, "rated_voltage": 24.0}
        d.update(over)
        return d

    def with_ds(d):
        def edit(data):
            del data["robot"]["motors"]["constant"]
            data["robot"]["motors"]["datasheet"] = d
        return edit

    expect_error(mutated(tmp_path, with_ds(ds(starting_torque=0.5))),
                 "robot.motors.datasheet.starting_torque", "rated_torque")
    expect_error(mutated(tmp_path, with_ds(ds(rated_speed=0))), "robot.motors.datasheet.rated_speed")
    d = ds()
    del d["rated_voltage"]
    expect_error(mutated(tmp_path, with_ds(d)), "robot.motors.datasheet.rated_voltage", "missing")
    expect_error(mutated(tmp_path, with_ds(ds(rpm=3000))), "robot.motors.datasheet.rpm", "unknown key")


def test_both_constant_and_datasheet(tmp_path):
    def edit(data):
        data["robot"]["motors"]["datasheet"] = {
            "starting_torque": 2.0, "rated_torque": 0.5, "rated_speed": 300.0, "rated_voltage": 24.0,
        }
    msg = expect_error(mutated(tmp_path, edit), "robot.motors")
    assert "exactly one" in msg


def test_neither_constant_nor_datasheet(tmp_path):
    expect_error(mutated(tmp_path, lambda d: d["robot"]["motors"].pop("constant")),
                 "robot.motors.constant", "missing required key")


# ---- error cases -----------------------------------------------------------------------


def _set(path: str, value: Any):
    """An edit setting data[a][b]... = value, path 'a.b.c' (ints index lists)."""
    keys = [int(k) if k.isdigit() else k for k in path.split(".")]

    def edit(data):
        node = data
        for k in keys[:-1]:
            node = node[k]
        node[keys[-1]] = value
    return edit


@pytest.mark.parametrize(
    "key, value, where",
    [
        ("robot.platform.mass", -1.0, "robot.platform.mass"),
        ("robot.platform.mass", 0, "robot.platform.mass"),
        ("robot.platform.yaw_inertia", 0.0, "robot.platform.yaw_inertia"),
        ("robot.platform.wheelbase", -0.6, "robot.platform.wheelbase"),
        ("robot.platform.com_offset", -0.01, "robot.platform.com_offset"),
        ("robot.platform.com_offset", 0.60, "robot.platform.com_offset"),
        ("robot.platform.com_offset", 0.75, "robot.platform.com_offset"),
        ("robot.wheels.radius", 0.0, "robot.wheels.radius"),
        ("robot.wheels.half_track", 0.0, "robot.wheels.half_track"),
        ("robot.wheels.mass", -1.5, "robot.wheels.mass"),
        ("robot.wheels.spin_inertia", 0.0, "robot.wheels.spin_inertia"),
        ("robot.wheels.yaw_inertia", -0.1, "robot.wheels.yaw_inertia"),
        ("robot.motors.gear_ratio", 0, "robot.motors.gear_ratio"),
        ("robot.motors.constant", -0.05, "robot.motors.constant"),
        ("robot.motors.resistance", 0.0, "robot.motors.resistance"),
        ("robot.motors.inductance", 0.0, "robot.motors.inductance"),
        ("robot.resistance.linear", -5.0, "robot.resistance.linear"),
        ("robot.resistance.angular", -1.0, "robot.resistance.angular"),
        ("robot.rolling_friction", -0.001, "robot.rolling_friction"),
        ("robot.gravity", -9.81, "robot.gravity"),
        ("simulation.dt", 0.0, "simulation.dt"),
        ("simulation.dt", -0.001, "simulation.dt"),
        ("simulation.dt", 6.0, "simulation.dt"),
        ("simulation.duration", 0.0, "simulation.duration"),
        ("simulation.dt", 1e-9, "simulation.dt"),  # 5e9 steps
        ("robot.platform.mass", 1e12, "robot.platform.mass"),
        ("voltages.1.U2", -2e9, "voltages[1].U2"),
        ("initial.x", 10**400, "initial.x"),
        ("voltages.1.t", -1.0, "voltages[1].t"),
    ],
)
def test_non_physical_or_implausible(tmp_path, key, value, where):
    msg = expect_error(mutated(tmp_path, _set(key, value)), where + ":", "expected")
    assert msg.startswith(f"{tmp_path / 'case.yaml'}: {where}: expected ")


@pytest.mark.parametrize(
    "key, value, where",
    [
        ("robot.platform.mass", "60 kg", "robot.platform.mass"),
        ("robot.platform.mass", True, "robot.platform.mass"),
        ("robot.wheels.radius", [0.08], "robot.wheels.radius"),
        ("robot.wheels.radius", {"value": 0.08}, "robot.wheels.radius"),
        ("robot.wheels.radius", None, "robot.wheels.radius"),
        ("robot.platform", [60.0, 4.0, 0.15, 0.6], "robot.platform"),
        ("robot.motors", "default", "robot.motors"),
        ("robot", None, "robot"),
        ("voltages", {"t": 0.0, "U1": 1.0, "U2": 1.0}, "voltages"),
        ("voltages", [], "voltages"),
        ("voltages.0", [0.0, 12.0, 12.0], "voltages[0]"),
        ("voltages.1.U1", "12V", "voltages[1].U1"),
        ("simulation", 5.0, "simulation"),
        ("initial.V", False, "initial.V"),
        ("name", 42, "name"),
        ("name", "", "name"),
    ],
)
def test_wrong_type(tmp_path, key, value, where):
    msg = expect_error(mutated(tmp_path, _set(key, value)), where + ":", "expected", "got")
    assert msg.startswith(f"{tmp_path / 'case.yaml'}: {where}: expected ")


def test_wrong_type_message_shape(tmp_path):
    msg = expect_error(mutated(tmp_path, _set("robot.platform.mass", "heavy")), "robot.platform.mass")
    assert msg.endswith("got 'heavy'")
    msg = expect_error(mutated(tmp_path, _set("robot.platform.mass", True)), "robot.platform.mass")
    assert msg.endswith("got True")


def test_exponent_without_dot_is_a_number(tmp_path):
    # YAML 1.1 would read 1e-3 as a string; the loader reads it as YAML 1.2 does.
    p = write_text(tmp_path, yaml.safe_dump(seed_mapping()).replace("dt: 0.001", "dt: 1e-3"))
    assert load_problem(p).simulation.dt == 1e-3


@pytest.mark.parametrize("literal", [".nan", ".NaN", ".inf", "-.inf", ".Inf"])
def test_nan_and_inf(tmp_path, literal):
    text = yaml.safe_dump(seed_mapping(), sort_keys=False)
    assert "mass: 60.0" in text
    p = write_text(tmp_path, text.replace("mass: 60.0", f"mass: {literal}", 1))
    msg = expect_error(p, "robot.platform.mass", "finite")


def test_nan_in_voltages_and_initial(tmp_path):
    expect_error(mutated(tmp_path, _set("voltages.1.U1", math.nan)), "voltages[1].U1", "finite")
    expect_error(mutated(tmp_path, _set("initial.Omega", math.inf)), "initial.Omega", "finite")
    expect_error(mutated(tmp_path, _set("simulation.duration", math.inf)), "simulation.duration")


@pytest.mark.parametrize(
    "edit, where",
    [
        (lambda d: d["robot"]["platform"].__setitem__("masss", 60.0), "robot.platform.masss"),
        (lambda d: d["robot"]["wheels"].__setitem__("colour", "red"), "robot.wheels.colour"),
        (lambda d: d["robot"].__setitem__("drag", 0.1), "robot.drag"),
        (lambda d: d["robot"]["resistance"].__setitem__("quadratic", 0.1), "robot.resistance.quadratic"),
        (lambda d: d["initial"].__setitem__("z", 0.0), "initial.z"),
        (lambda d: d["simulation"].__setitem__("method", "rk4"), "simulation.method"),
        (lambda d: d["voltages"][1].__setitem__("U3", 1.0), "voltages[1].U3"),
        (lambda d: d.__setitem__("target", {"kind": "line", "zz": 1.0}), "target.zz"),
        (lambda d: d.__setitem__("zz_section", {}), "zz_section"),
        (lambda d: d.__setitem__(7, 1), "7"),
    ],
)
def test_unknown_keys(tmp_path, edit, where):
    msg = expect_error(mutated(tmp_path, edit), f": {where}: unknown key (expected one of: ")


def test_unknown_key_message_exact(tmp_path):
    def edit(d):
        p = d["robot"]["platform"]
        p["masss"] = p.pop("mass")
    p = mutated(tmp_path, edit)
    msg = expect_error(p)
    assert msg == (
        f"{p}: robot.platform.masss: unknown key "
        "(expected one of: com_offset, mass, wheelbase, yaw_inertia)"
    )


@pytest.mark.parametrize(
    "path",
    [
        "robot",
        "robot.platform",
        "robot.platform.com_offset",
        "robot.wheels.radius",
        "robot.wheels.spin_inertia",
        "robot.motors.gear_ratio",
        "robot.motors.inductance",
        "simulation.duration",
        "voltages.0.t",
        "voltages.1.U2",
    ],
)
def test_missing_required_key(tmp_path, path):
    keys = [int(k) if k.isdigit() else k for k in path.split(".")]

    def edit(data):
        node = data
        for k in keys[:-1]:
            node = node[k]
        del node[keys[-1]]

    where = keys[0] + "".join(f"[{k}]" if isinstance(k, int) else f".{k}" for k in keys[1:])
    p = mutated(tmp_path, edit)
    msg = expect_error(p)
    assert msg == f"{p}: {where}: missing required key"


def test_voltages_out_of_order(tmp_path):
    def edit(d):
        d["voltages"] = [
            {"t": 0.0, "U1": 1.0, "U2": 1.0},
            {"t": 1.0, "U1": 2.0, "U2": 2.0},
            {"t": 2.0, "U1": 3.0, "U2": 3.0},
            {"t": 1.5, "U1": 4.0, "U2": 4.0},
        ]
    p = mutated(tmp_path, edit)
    msg = expect_error(p)
    assert msg == (
        f"{p}: voltages[3].t: expected a time greater than voltages[2].t = 2.0, got 1.5"
    )


def test_voltages_repeated_time(tmp_path):
    expect_error(mutated(tmp_path, _set("voltages.1.t", 0.0)), "voltages[1].t", "greater than")


def test_first_time_not_zero(tmp_path):
    msg = expect_error(mutated(tmp_path, _set("voltages.0.t", 0.5)), "voltages[0].t", "got 0.5")


def test_voltages_without_simulation(tmp_path):
    p = mutated(tmp_path, lambda d: d.pop("simulation"))
    msg = expect_error(p, "simulation", "missing required key", "voltages")


def test_simulation_without_voltages(tmp_path):
    expect_error(mutated(tmp_path, lambda d: d.pop("voltages")), "voltages", "missing required key")


# ---- file-level errors -----------------------------------------------------------------


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n"])
def test_empty_file(tmp_path, text):
    expect_error(write_text(tmp_path, text), "empty file")


@pytest.mark.parametrize(
    "text",
    ["robot: [unclosed", "robot:\n  platform: {mass: 60\n", "a: b: c\n", "\tkey: 1\n", "- a\nb: 1\n"],
)
def test_not_yaml(tmp_path, text):
    msg = expect_error(write_text(tmp_path, text), "invalid YAML", "line ")


def test_top_level_not_a_mapping(tmp_path):
    expect_error(write(tmp_path, [seed_mapping()]), "expected a mapping", "got [")
    expect_error(write_text(tmp_path, "just a string\n"), "expected a mapping", "'just a string'")
    expect_error(write_text(tmp_path, "42\n"), "expected a mapping", "got 42")


def test_duplicate_key(tmp_path):
    text = yaml.safe_dump(seed_mapping(), sort_keys=False).replace(
        "mass: 60.0", "mass: 60.0\n    mass: 70.0", 1
    )
    assert "mass: 70.0" in text
    expect_error(write_text(tmp_path, text), "duplicate key", "'mass'")


def test_missing_file_and_directory(tmp_path):
    expect_error(tmp_path / "nope.yaml", "no such file")
    d = tmp_path / "a_dir.yaml"
    d.mkdir()
    expect_error(d, "directory")


def test_not_utf8(tmp_path):
    p = tmp_path / "bin.yaml"
    p.write_bytes(b"name: \xff\xfe\x00\n")
    expect_error(p, "UTF-8")


def test_python_tags_are_not_executed(tmp_path):
    p = write_text(tmp_path, "robot: !!python/object/apply:os.system ['echo hi']\n")
    expect_error(p, "invalid YAML")


def test_multiline_values_stay_on_one_line(tmp_path):
    expect_error(mutated(tmp_path, _set("name", "two\nlines")), "name")
    expect_error(mutated(tmp_path, _set("robot.platform.mass", "a\nb\nc")), "robot.platform.mass")
    expect_error(mutated(tmp_path, lambda d: d["robot"].__setitem__("x\ny", 1)), "unknown key")
    expect_error(mutated(tmp_path, _set("robot.platform.mass", "x" * 10_000)), "robot.platform.mass")


# ---- robustness: arbitrary YAML never escapes as another exception ----------------------

_leaf = st.one_of(
    st.none(), st.booleans(), st.integers(), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
)
_tree = st.recursive(
    _leaf,
    lambda kids: st.one_of(st.lists(kids, max_size=4), st.dictionaries(st.text(max_size=8), kids, max_size=4)),
    max_leaves=20,
)


@pytest.mark.slow
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=_tree)
def test_arbitrary_data_gives_problem_error(data):
    try:
        parse_problem(data, "fuzz.yaml")
    except ProblemError as err:
        msg = str(err)
        assert msg.startswith("fuzz.yaml: ") and len(msg.splitlines()) == 1


_paths = [
    ("robot", "platform", "mass"), ("robot", "platform", "com_offset"),
    ("robot", "wheels", "radius"), ("robot", "motors", "constant"),
    ("robot", "rolling_friction"), ("simulation", "dt"), ("simulation", "duration"),
    ("voltages", 1, "t"), ("voltages", 0, "U1"), ("initial", "psi"),
]


@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(where=st.sampled_from(_paths), value=_tree)
def test_corrupting_one_leaf(where, value):
    data = copy.deepcopy(_SEED)
    node = data
    for k in where[:-1]:
        node = node[k]
    node[where[-1]] = value
    try:
        prob = parse_problem(data, "fuzz.yaml")
    except ProblemError as err:
        msg = str(err)
        assert len(msg.splitlines()) == 1
        assert msg.startswith("fuzz.yaml: " + where[0])
    else:
        # accepted: then it was a plausible finite number, stored as a float
        assert isinstance(value, (int, float)) and not isinstance(value, bool)
        assert math.isfinite(value) and abs(value) <= 1e9
        assert isinstance(prob.robot.platform.mass, float)


_SEED = seed_mapping()
