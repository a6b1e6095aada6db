"""Problem names and edge values through the command line: a run
folder named like a shipped problem does not hide it, and values that would break the
derived quantities are one-line errors with exit code 2, in validate and in simulate."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from gaussopt.cli import main
from gaussopt.problem import default_problem_path
from gaussopt.problem.files import parse_yaml

from helpers import subprocess_env


def test_an_output_folder_of_the_same_name_does_not_hide_the_problem(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    for _ in range(2):  # the second time, ./seed_turn is a folder
        assert main(["simulate", "seed_turn", "--out", "seed_turn", "--no-plots", "--quiet"]) == 0
    assert json.loads((tmp_path / "seed_turn" / "summary.json").read_text())["name"] == "seed_turn"
    assert main(["validate", "seed_turn"]) == 0
    assert "ok" in capsys.readouterr().out


def test_a_folder_path_is_still_refused(tmp_path, capsys):
    d = tmp_path / "seed_turn"
    d.mkdir()
    assert main(["validate", str(d)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "directory" in err[0]


def _bad_file(tmp_path: Path, section: str, key: str, value: float) -> Path:
    data = parse_yaml(default_problem_path().read_text(encoding="utf-8"))
    data["robot"][section][key] = value
    path = tmp_path / f"bad_{key}.yaml"
    import yaml

    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


@pytest.mark.parametrize("section, key, value", [
    ("wheels", "radius", 5e-324),
    ("motors", "gear_ratio", 5e-324),
    ("platform", "mass", 1e-310),
    ("wheels", "radius", 1e-170),
])
@pytest.mark.parametrize("command", ["validate", "simulate"])
def test_edge_of_floating_point_values_are_refused(tmp_path, capsys, section, key, value, command):
    path = _bad_file(tmp_path, section, key, value)
    args = [command, str(path)] + (["--out", str(tmp_path / "run"), "--quiet"] if command == "simulate" else [])
    assert main(args) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and f"robot.{section}.{key}" in err[0] and "Traceback" not in captured.err, captured.err
    assert "RuntimeWarning" not in captured.err


@pytest.mark.slow
def test_edge_values_as_the_installed_command(tmp_path):
    """Through a real process: no stray numpy warning before the message."""
    path = _bad_file(tmp_path, "platform", "mass", 1e-310)
    res = subprocess.run([sys.executable, "-m", "gaussopt", "validate", str(path)], capture_output=True,
                         text=True, env=subprocess_env(), timeout=120)
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "robot.platform.mass" in res.stderr, res.stderr
