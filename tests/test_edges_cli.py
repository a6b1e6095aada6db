"""The command line's rough edges: a closed standard output ends a command quietly, a usage
error is one line, ``gaussopt problems`` lists each problem under its kind with its whole
first sentence, and completion offers files after ``identify --log`` and folders after
``track --plan``."""

from __future__ import annotations

import subprocess
import sys

import pytest

from gaussopt.cli import main
from gaussopt.cli.main import parser
from gaussopt.cli.validate import first_sentence
from helpers import subprocess_env

from test_edges import _complete, _lines


@pytest.mark.parametrize("argv", [["problems"], ["validate", "seed_turn"]], ids=["problems", "validate"])
def test_a_closed_stdout_ends_the_command_quietly(argv):
    proc = subprocess.Popen([sys.executable, "-m", "gaussopt", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=subprocess_env())
    proc.stdout.close()  # the reader is gone before the first line, as `| head -0` would be
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 0
    assert "Traceback" not in err and "BrokenPipe" not in err and err.strip() == "", err


@pytest.mark.parametrize("argv, word", [
    (["track", "track_rough", "--controller", "pid"], "pid"),
    (["track", "track_rough", "--seed", "abc"], "abc"),
    (["simulate", "seed_turn", "--runs", "x"], "x"),
    (["nosuch"], "nosuch"),
])
def test_an_argument_error_is_one_line(capsys, argv, word):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    cap = capsys.readouterr()
    err = _lines(cap.err)
    assert len(err) == 1, err
    assert err[0].startswith("gaussopt") and "error:" in err[0] and word in err[0]
    assert "usage:" not in cap.err and cap.out == ""


@pytest.mark.parametrize("text, first", [
    ("the seed's Fig. 4b. The default robot", "the seed's Fig. 4b."),
    ("rolling friction (eq. 16) holding. Then more", "rolling friction (eq. 16) holding."),
    ("a turn (see the note. It holds) and more. Next", "a turn (see the note. It holds) and more."),
    ("e.g. a robot, i.e. one. 12 V after", "e.g. a robot, i.e. one."),
    ("no full stop at all", "no full stop at all"),
    ("ends here.", "ends here."),
])
def test_first_sentence_skips_abbreviations_and_parentheses(text, first):
    assert first_sentence(text) == first


def test_problems_lists_each_problem_under_its_kind(capsys):
    assert main(["problems"]) == 0
    rows = {r.split()[0]: r.split(None, 2) for r in _lines(capsys.readouterr().out)[1:]}
    assert rows["identify_demo"][1] == "identify"
    assert rows["track_rough"][1] == "track"
    assert rows["figure_eight"][1] == "optimize" and rows["seed_turn"][1] == "simulate"
    assert rows["load_jump"][2] == "the seed's Fig. 4b."
    assert rows["stick_breakaway"][2] == "rolling friction (eq. 16) holding the wheels still."


def test_completion_after_log_and_plan(tmp_path, capsys):
    assert main(["completion", "bash"]) == 0
    script = capsys.readouterr().out
    (tmp_path / "plan_dir").mkdir()
    (tmp_path / "log_a.csv").write_text("t,U1,U2\n")
    assert _complete(script, ["gaussopt", "identify", "identify_demo", "--log", "log_"], tmp_path) == ["log_a.csv"]
    assert _complete(script, ["gaussopt", "track", "track_rough", "--plan", "pl"], tmp_path) == ["plan_dir"]
    assert _complete(script, ["gaussopt", "track", "track_rough", "--plan", "log_"], tmp_path) == []


@pytest.mark.parametrize("command", ["simulate", "track", "identify"])
def test_the_run_commands_help_has_a_description_and_examples(capsys, command):
    with pytest.raises(SystemExit) as stop:
        main([command, "-h"])
    assert stop.value.code == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    usage_end = next(k for k, line in enumerate(lines) if line == "")
    assert lines[usage_end + 1].strip(), "a description follows the usage"
    examples = out.split("examples:\n", 1)[1].splitlines()
    commands = [line.split("  ")[1] for line in examples if line.startswith(f"  gaussopt {command}")]
    assert commands, out
    for cmd in commands:  # every example parses
        args = parser().parse_args(cmd.split()[1:])
        assert args.command == command


@pytest.mark.parametrize("command", ["report", "animate"])
def test_report_and_animate_help_name_every_kind_of_folder(capsys, command):
    with pytest.raises(SystemExit):
        main([command, "-h"])
    out = " ".join(capsys.readouterr().out.split())
    for kind in ("simulate", "optimize", "track", "identify"):
        assert f"`{kind}" in out or f"gaussopt {kind}" in out, (kind, out)
    assert "--runs N" in out
