"""The problem-file schema: the exported JSON Schema is a valid schema, every shipped
problem satisfies it, and it refuses what the loader refuses for a key's own reasons (type,
range, unknown or missing key, choice). An independent validator (the jsonschema library)
checks the export; the loader's own messages are tested in test_problem.py."""

from __future__ import annotations

import copy
import json
import math

import pytest

from gaussopt.cli import main
from gaussopt.problem import ProblemError, load_problem, parse_problem, shipped_problems
from gaussopt.problem.files import parse_yaml
from gaussopt.problem.sections import json_schema

jsonschema = pytest.importorskip("jsonschema")

SCHEMA = json_schema()
VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)


def _data(name: str):
    path = next(p for p in shipped_problems() if p.stem == name)
    return parse_yaml(path.read_text(encoding="utf-8"))


def test_the_export_is_a_valid_schema():
    jsonschema.Draft202012Validator.check_schema(SCHEMA)
    assert SCHEMA["required"] == ["robot"] and SCHEMA["additionalProperties"] is False


@pytest.mark.parametrize("path", shipped_problems(), ids=lambda p: p.stem)
def test_every_shipped_problem_satisfies_the_schema(path):
    data = parse_yaml(path.read_text(encoding="utf-8"))  # YAML 1.2 numbers, as editors read them
    errors = sorted(VALIDATOR.iter_errors(data), key=str)
    assert not errors, [e.message for e in errors]
    load_problem(path)  # and the loader agrees


def _set(data, keys, value):
    node = data
    for k in keys[:-1]:
        node = node[k]
    if value is _DELETE:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value


_DELETE = object()

# (problem, key path, value): each is refused by the loader for the key's own reason
REFUSED = [
    ("seed_turn", ("robot", "platform", "mass"), -1.0),
    ("seed_turn", ("robot", "platform", "mass"), "60 kg"),
    ("seed_turn", ("robot", "platform", "mass"), 2e9),
    ("seed_turn", ("robot", "platform", "masss"), 60.0),
    ("seed_turn", ("robot", "platform", "mass"), _DELETE),
    ("seed_turn", ("robot", "wheels", "yaw_inertia"), -0.1),
    ("seed_turn", ("robot", "motors", "inductance"), 0.0),
    ("seed_turn", ("robot", "drag"), 0.1),
    ("seed_turn", ("initial", "V"), "fast"),
    ("seed_turn", ("voltages",), []),
    ("seed_turn", ("voltages", 0, "U3"), 1.0),
    ("seed_turn", ("simulation", "dt"), 0.0),
    ("seed_turn", ("simulation", "method"), "rk4"),
    ("seed_turn", ("seed",), -3),
    ("seed_turn", ("name",), ""),
    ("seed_turn", ("zz_section",), {}),
    ("figure_eight", ("target", "kind"), "spiral"),
    ("figure_eight", ("target", "amplitude"), -1.0),
    ("figure_eight", ("target", "colour"), "red"),
    ("figure_eight", ("optimize", "scheme"), "euler"),
    ("figure_eight", ("optimize", "intervals"), 0),
    ("figure_eight", ("optimize", "degree"), 2.5),
    ("figure_eight", ("optimize", "voltage_hold"), "cubic"),
    ("figure_eight", ("optimize", "final"), {"z": 1.0}),
    ("figure_eight", ("optimize", "ipopt"), {"tol": [1]}),
    ("rough_road", ("disturbances", "road", "kind"), "gravel"),
    ("rough_road", ("disturbances", "road", "suspension", "stiffness"), -1.0),
    ("rough_road", ("disturbances", "road", "width"), _DELETE),
    ("load_jump", ("disturbances", "payload", "mode"), "thrown"),
    ("load_jump", ("disturbances", "payload", "position"), [0.1]),
]


@pytest.mark.parametrize("name, keys, value", REFUSED, ids=lambda v: str(v))
def test_the_schema_refuses_what_the_loader_refuses(name, keys, value):
    data = copy.deepcopy(_data(name))
    _set(data, list(keys), value)
    with pytest.raises(ProblemError):
        parse_problem(data, "case.yaml")
    assert not VALIDATOR.is_valid(data), (keys, value)


def test_defaults_and_descriptions_come_from_the_declarations():
    robot = SCHEMA["properties"]["robot"]["properties"]
    assert robot["gravity"]["default"] == 9.81
    assert "m1 [kg]" in robot["platform"]["properties"]["mass"]["description"]
    opt = SCHEMA["properties"]["optimize"]["properties"]
    assert opt["scheme"]["enum"] == ["legendre", "radau", "hermite_simpson"]
    assert opt["intervals"]["default"] == 100
    # a voltage schedule needs a simulation section, and the reverse
    assert SCHEMA["dependentRequired"]["voltages"] == ["simulation"]


def test_schema_command_prints_and_writes(tmp_path, capsys):
    assert main(["schema"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads(json.dumps(SCHEMA))
    out = tmp_path / "problem.schema.json"
    assert main(["schema", "--out", str(out)]) == 0
    assert json.loads(out.read_text(encoding="utf-8")) == printed
    assert main(["schema", "--out", str(tmp_path)]) == 2
    assert "expected a file name" in capsys.readouterr().err


# ---- numbers at the edge of floating point (derived quantities stay finite) ----------------


@pytest.mark.parametrize("keys, value, fragment", [
    (("robot", "wheels", "radius"), 5e-324, "plausible magnitude"),
    (("robot", "motors", "gear_ratio"), 5e-324, "plausible magnitude"),
    (("robot", "platform", "mass"), 1e-310, "plausible magnitude"),
    (("robot", "wheels", "radius"), 1e-170, "derived quantities"),   # r^2 underflows to 0
    (("robot", "motors", "constant"), 1e-160, "derived quantities"),  # n c with n = 20: fine, but...
])
def test_values_that_break_the_derived_quantities_are_refused(keys, value, fragment, recwarn):
    data = copy.deepcopy(_data("seed_turn"))
    _set(data, list(keys), value)
    if keys[-1] == "constant":
        _set(data, ["robot", "motors", "gear_ratio"], 1e-160)  # ... n c = 1e-320 underflows
    with pytest.raises(ProblemError) as info:
        parse_problem(data, "case.yaml")
    msg = str(info.value)
    assert len(msg.splitlines()) == 1 and msg.startswith("case.yaml: robot.") and fragment in msg, msg
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


def test_tiny_but_normal_values_still_load():
    """A plausible small robot stays legal: the floor is the float format's, not a taste."""
    data = copy.deepcopy(_data("seed_turn"))
    _set(data, ["robot", "motors", "inductance"], 1e-6)
    _set(data, ["robot", "wheels", "spin_inertia"], 1e-9)
    robot = parse_problem(data, "case.yaml").robot
    assert math.isfinite(robot.m) and robot.motors.inductance == 1e-6
