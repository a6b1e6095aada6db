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


# ---- names are data, not paths: the default --out is runs/<a safe folder name> -----------

def _named(tmp_path: Path, name) -> Path:
    import yaml

    data = parse_yaml(default_problem_path().read_text(encoding="utf-8"))
    data["name"] = name
    data["simulation"]["duration"] = 0.05
    path = tmp_path / "problem.yaml"
    path.write_text(yaml.safe_dump(data, allow_unicode=True), encoding="utf-8")
    return path


def _only_inside(root: Path, outside: Path) -> None:
    """Everything the run wrote is under ``root / "runs"``, in one folder."""
    written = [p for p in outside.rglob("*") if p.is_file() and p.name != "problem.yaml"]
    assert written and all(root / "runs" in p.parents for p in written), written
    assert len({p.parent for p in written}) == 1


@pytest.mark.parametrize("name", ["../../escaped_run", "..", "a/../../b", "..\\..\\win", "./.hidden"])
def test_a_name_with_dots_and_separators_stays_inside_runs(tmp_path, monkeypatch, name):
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    path = _named(work, name)
    monkeypatch.chdir(work)
    assert main(["simulate", str(path), "--no-plots", "--quiet"]) == 0
    _only_inside(work, tmp_path)
    (folder,) = {p.parent for p in (work / "runs").rglob("summary.json")}
    assert folder.parent == work / "runs" and not folder.name.startswith(".")
    # the name itself is kept as data
    assert json.loads((folder / "summary.json").read_text())["name"] == name


def test_an_absolute_name_is_a_folder_under_runs(tmp_path, monkeypatch):
    target = tmp_path / "elsewhere" / "abs_run"
    work = tmp_path / "work"
    work.mkdir()
    path = _named(work, str(target))
    monkeypatch.chdir(work)
    assert main(["simulate", str(path), "--no-plots", "--quiet"]) == 0
    assert not target.exists() and not (tmp_path / "elsewhere").exists()
    _only_inside(work, tmp_path)


@pytest.mark.parametrize("name", ["x" * 5000, "é" * 300, "a\u202eb", "a\tb"])
def test_long_and_odd_names_give_a_bounded_folder_name(name):
    from gaussopt.problem.names import MAX_FOLDER_BYTES, folder_name

    folder = folder_name(name)
    assert folder and len(folder.encode("utf-8")) <= MAX_FOLDER_BYTES
    assert "/" not in folder and "\\" not in folder and folder not in (".", "..")
    assert folder.isprintable() and not folder.startswith(".")


def test_two_long_names_that_share_a_prefix_get_two_folders():
    from gaussopt.problem.names import folder_name

    assert folder_name("x" * 500 + "a") != folder_name("x" * 500 + "b")


@pytest.mark.parametrize("name", ["", "   ", "...", "/", "\x00", "CON", "nul.txt"])
def test_degenerate_names_still_give_a_usable_folder(name):
    from gaussopt.problem.names import folder_name

    folder = folder_name(name)
    assert folder and folder not in (".", "..") and "/" not in folder and "\x00" not in folder
    assert folder.split(".")[0].upper() not in ("CON", "NUL")


def test_shipped_names_are_their_own_folder_names():
    from gaussopt.problem import shipped_problems
    from gaussopt.problem.names import folder_name

    for p in shipped_problems():
        assert folder_name(p.stem) == p.stem


def test_a_control_character_in_a_name_is_refused_in_one_line(tmp_path, capsys):
    path = tmp_path / "ctl.yaml"
    text = default_problem_path().read_text(encoding="utf-8")
    path.write_text('name: "bad\\x1b[31mname"\n' + text.replace("name:", "# name:"), encoding="utf-8")
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "name" in err and "\x1b" not in err, err


def test_no_command_makes_a_folder_of_the_raw_name():
    """Every command's default --out goes through ``output_folder`` (the safe name)."""
    from helpers import ROOT

    for path in (ROOT / "src" / "gaussopt" / "cli").glob("*.py"):
        text = path.read_text(encoding="utf-8")
        assert '/ problem.name' not in text and "/ problem.name" not in text, path
