"""Cases the fuzzing of the ``optimize``, ``identify`` and ``control`` settings found: a
friction sign narrower than the NLP's derivatives can hold (they overflow to NaN, and
CasADi prints its warnings and asserts) is refused in one line before the work; a
solver's own assertion during a fit is one line and exit 3."""

from __future__ import annotations

import pytest
import yaml

from gaussopt.cli import main
from gaussopt.problem import load_problem, resolve_problem


def _with(tmp_path, name: str, section: str, **values):
    data = yaml.safe_load(resolve_problem(name).read_text())
    data.setdefault(section, {}).update(values)
    path = tmp_path / f"{name}.yaml"
    if section == "identify":  # the log is found beside the file
        (tmp_path / "identify_demo.csv").write_bytes(resolve_problem(name).with_name("identify_demo.csv").read_bytes())
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("name, section, key", [
    ("waypoints", "optimize", "friction_smoothing"),
    ("waypoints", "optimize", "friction_smoothing_start"),
    ("identify_demo", "identify", "friction_smoothing"),
])
@pytest.mark.parametrize("eps", [1e-300, 1e-12])
def test_a_friction_sign_too_narrow_is_refused(tmp_path, capsys, name, section, key, eps):
    path = _with(tmp_path, name, section, **{key: eps})
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{section}.{key}: expected a width of at least 1e-09 rad/s" in err[0], err


def test_the_narrowest_friction_sign_is_accepted(tmp_path):
    path = _with(tmp_path, "identify_demo", "identify", friction_smoothing=1e-9)
    assert load_problem(path).identify.friction_smoothing == 1e-9
    assert load_problem(_with(tmp_path, "waypoints", "optimize", friction_smoothing=1e-9)).optimize is not None


def test_a_solver_assertion_in_a_fit_is_one_line_and_exit_3(tmp_path, capsys, monkeypatch):
    from gaussopt.estimation import identifier

    def broken(self):
        raise RuntimeError('Error in Function::call for \'x\' [MX] at .../casadi/core/function.cpp:1401:\n'
                           '.../casadi/interfaces/csparse/csparse_interface.cpp:111: Assertion "!isnan(A[k])" '
                           'failed:\nNonzero 16 is not-a-number')

    monkeypatch.setattr(identifier.Identifier, "solve", broken)
    path = _with(tmp_path, "identify_demo", "identify")
    out = tmp_path / "out"
    assert main(["identify", str(path), "--out", str(out), "--quiet", "--no-plots"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gaussopt: identify: the fit failed in the solver:"), err
    assert "Nonzero 16 is not-a-number" in err[0] and "isnan" in err[0]
    assert not out.exists()  # nothing was written: the folder made for it is gone again
    kept = tmp_path / "kept"  # a folder that was there before is the user's: it stays
    kept.mkdir()
    assert main(["identify", str(path), "--out", str(kept), "--quiet", "--no-plots"]) == 3
    assert kept.is_dir()
