"""``gaussopt validate`` warns (exit 0) when a problem's step is coarse for its motors: the
rule simulate's energy-balance warning names (dt over half of L/R), on robots and steps
unlike the shipped ones; and a run refused for lack of disk space leaves no output folder
it made."""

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


def _refused_for_space(tmp_path, monkeypatch, capsys, out):
    import shutil

    from gaussopt.cli import simulate as cli_simulate

    tree = yaml.safe_load((shipped_problems()[0].parent / "straight.yaml").read_text(encoding="utf-8"))
    tree["name"] = "long_straight"
    tree["simulation"].update(duration=2e4, dt=0.002)
    path = tmp_path / "long_straight.yaml"
    path.write_text(yaml.safe_dump(tree), encoding="utf-8")
    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(cli_simulate.shutil, "disk_usage",
                        lambda where: type(usage)(usage.total, usage.total - 10**6, 10**6))
    assert main(["simulate", str(path), "--out", str(out), "--no-plots"]) == 2
    err = _lines(capsys.readouterr().err)
    assert len(err) == 1 and "are free there" in err[0]


def test_a_run_refused_for_space_leaves_no_folder(tmp_path, monkeypatch, capsys):
    out = tmp_path / "new" / "deeper" / "run"
    _refused_for_space(tmp_path, monkeypatch, capsys, out)
    assert not (tmp_path / "new").exists()


def test_a_run_refused_for_space_keeps_folders_that_were_there(tmp_path, monkeypatch, capsys):
    (tmp_path / "kept").mkdir()
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("the user's\n")
    _refused_for_space(tmp_path, monkeypatch, capsys, tmp_path / "kept" / "run")
    assert (tmp_path / "kept").is_dir() and not (tmp_path / "kept" / "run").exists()
    _refused_for_space(tmp_path, monkeypatch, capsys, tmp_path / "mine")
    assert (tmp_path / "mine" / "notes.txt").read_text() == "the user's\n"
