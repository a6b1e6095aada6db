"""``gaussopt validate`` warns (exit 0) when a problem's step is coarse for its motors: the
rule simulate's energy-balance warning names (dt over half of L/R), on robots and steps
unlike the shipped ones."""

from __future__ import annotations

import pytest
import yaml

from gaussopt.cli import main
from gaussopt.problem import load_problem, shipped_problems
from gaussopt.simulation.result import run_warnings

from test_edges import _lines


def _problem(tmp_path, resistance, inductance, dt):
    tree = yaml.safe_load((shipped_problems()[0].parent / "straight.yaml").read_text(encoding="utf-8"))
    tree["name"] = "other_motors"
    tree["robot"]["motors"].update(resistance=resistance, inductance=inductance)
    tree["simulation"]["dt"] = dt
    path = tmp_path / "other_motors.yaml"
    path.write_text(yaml.safe_dump(tree), encoding="utf-8")
    return path


@pytest.mark.parametrize("resistance, inductance, dt, warns", [
    (2.0, 0.04, 0.015, True),    # L/R = 20 ms, dt = 0.75 L/R
    (2.0, 0.04, 0.008, False),   # dt = 0.4 L/R
    (0.5, 0.0005, 1.0, True),    # L/R = 1 ms against 1 s
    (0.5, 0.0005, 0.0004, False),
])
def test_validate_warns_of_a_step_coarse_for_the_motors(tmp_path, capsys, resistance, inductance, dt, warns):
    path = _problem(tmp_path, resistance, inductance, dt)
    assert main(["validate", str(path)]) == 0
    cap = capsys.readouterr()
    assert cap.out.startswith(f"{path}: ok")
    err = _lines(cap.err)
    tau = inductance / resistance
    assert (dt > 0.5 * tau) == warns
    if warns:
        assert len(err) == 1 and err[0].startswith("gaussopt: warning:")
        assert f"{dt / tau:.3g} x" in err[0] and f"dt <= {0.5 * tau:.3g} s" in err[0]
    else:
        assert err == []


def test_the_same_rule_names_the_step_in_a_runs_warning(tmp_path):
    problem = load_problem(_problem(tmp_path, 2.0, 0.04, 0.015))
    balance = {"residual": 1.0, "electrical_in": 10.0}
    [warning] = run_warnings(problem, balance)
    assert "0.75 x the motors' electrical time constant L/R = 0.02 s" in warning


def test_no_shipped_problem_warns(capsys):
    assert main(["validate", *[str(p) for p in shipped_problems()]]) == 0
    assert "warning" not in capsys.readouterr().err
