"""Ensemble progress on a pipe: a line at every 10 % and at least every interval while runs
finish, each with the time left at the rate so far (a fake clock gives the times)."""

from __future__ import annotations

import io
import re

from gaussopt.runtime.progress import TextProgress, time_left_text


class _Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_a_slow_ensemble_on_a_pipe_shows_lines_between_deciles_with_time_left():
    log, clock = io.StringIO(), _Clock()
    bar = TextProgress(log, interval=5.0, clock=clock)
    for done in range(1, 31):  # a run every 2 s out of 1000 runs: 10 % takes 200 s
        clock.t += 2.0
        bar(done, 1000)
    lines = log.getvalue().splitlines()
    assert len(lines) == 10  # at 3, 6, 9, ... runs: every 6 s (the first after 5 s or more)
    assert lines[0] == "  3/1000 runs (0 %), 6.0 s, 0.50 runs/s, about 33.2 min left"
    assert lines[-1].startswith("  30/1000 runs (3 %), 60.0 s, 0.50 runs/s, about 32.3 min left")


def test_deciles_still_come_at_once_and_the_last_line_has_no_time_left():
    log, clock = io.StringIO(), _Clock()
    bar = TextProgress(log, interval=1e9, clock=clock)
    for done in range(1, 101):
        clock.t += 0.1
        bar(done, 100)
    lines = log.getvalue().splitlines()
    assert len(lines) == 10
    assert lines[0] == "  10/100 runs (10 %), 1.0 s, 10.00 runs/s, about 9 s left"
    assert lines[-1] == "  100/100 runs (100 %), 10.0 s, 10.00 runs/s"


def test_time_left_text():
    assert time_left_text(12.4) == "about 12 s left"
    assert time_left_text(210.0) == "about 3.5 min left"
    assert time_left_text(7560.0) == "about 2.1 h left"


def test_animate_shows_its_frames_as_it_draws_them(tmp_path, monkeypatch, capsys):
    import yaml

    from gaussopt.cli import main
    from gaussopt.problem import resolve_problem

    tree = yaml.safe_load(resolve_problem("straight").read_text())
    tree["name"] = "short_straight"
    tree["simulation"].update(duration=0.5, dt=0.002)
    problem = tmp_path / "short_straight.yaml"
    problem.write_text(yaml.safe_dump(tree))
    run = tmp_path / "run"
    assert main(["simulate", str(problem), "--out", str(run), "--no-plots", "--quiet"]) == 0
    monkeypatch.setenv("GAUSSOPT_PROGRESS_INTERVAL", "1e-9")  # a line per frame on a pipe
    assert main(["animate", str(run), "--max-frames", "6", "--fps", "10"]) == 0
    err = capsys.readouterr().err.splitlines()
    frames = [line for line in err if line.startswith("  animating ")]
    assert frames and re.match(r"  animating (\d+)/\1 frames \(100 %\)", frames[-1]), err
    assert any("left" in line for line in frames[:-1])
    assert (run / "animation.gif").is_file()
