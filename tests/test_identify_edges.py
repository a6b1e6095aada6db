"""The rough edges of ``identify`` and ``optimize`` that a new user hits: progress on a
terminal and on a pipe, and the message of a missing warm start.

The fits here run on a short part (2 s) of the shipped demo log, so that a run takes
seconds: its first 201 rows, the demo's problem file with that log.
"""

from __future__ import annotations

import os
import pty
import select
import subprocess
import sys
import time

import pytest
import yaml

from gaussopt.problem import resolve_problem
from helpers import subprocess_env

pytestmark = pytest.mark.slow

TIMEOUT_S = 300


def _short_demo(tmp_path, rows: int = 201):
    """The demo problem with its log cut to its first ``rows`` rows, and its guesses."""
    demo = resolve_problem("identify_demo")
    lines = (demo.parent / "identify_demo.csv").read_text(encoding="utf-8").splitlines()
    (tmp_path / "short.csv").write_text("\n".join(lines[: rows + 1]) + "\n", encoding="utf-8")
    data = yaml.safe_load(demo.read_text(encoding="utf-8"))
    data["identify"]["log"] = "short.csv"
    data["simulation"]["duration"] = float(lines[rows].split(",")[0])
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path, data


def _run_in_pty(args, cwd) -> tuple[int, str]:
    """Run ``python -m gaussopt args`` with stdin, stdout and stderr on a pseudo-terminal;
    (exit code, everything it wrote)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "gaussopt", *args], stdin=slave, stdout=slave, stderr=slave,
                            cwd=cwd, env=subprocess_env(), close_fds=True)
    os.close(slave)
    out = b""
    deadline = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline:
        ready, _, _ = select.select([master], [], [], 0.5)
        if ready:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # the child closed the terminal
                break
            if not chunk:
                break
            out += chunk
        elif proc.poll() is not None:
            break
    rc = proc.wait(timeout=30)
    os.close(master)
    return rc, out.decode("utf-8", "replace")


def test_identify_on_a_terminal_draws_its_progress_and_fits(tmp_path):
    path, data = _short_demo(tmp_path)
    rc, text = _run_in_pty(["identify", str(path), "--out", str(tmp_path / "out"), "--no-plots"], tmp_path)
    assert "Traceback" not in text and "AttributeError" not in text, text
    assert rc == 0, text
    assert "identifying" in text and "\r" in text  # the line drawn in place
    fitted = yaml.safe_load((tmp_path / "out" / "identified.yaml").read_text(encoding="utf-8"))
    guess = data["robot"]["motors"]["constant"]
    # the fit moved c from its guess 0.06 towards the log's 0.05
    assert abs(fitted["robot"]["motors"]["constant"] - 0.05) < 0.5 * abs(guess - 0.05)


def test_identify_on_a_pipe_prints_progress_lines(tmp_path):
    path, _ = _short_demo(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "gaussopt", "identify", str(path), "--out", str(tmp_path / "out"),
                           "--no-plots"], capture_output=True, text=True, timeout=TIMEOUT_S,
                          env=subprocess_env(GAUSSOPT_PROGRESS_INTERVAL="0.05"))
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if "identifying" in ln]
    assert lines and "setting up" in lines[0]  # at once, before the NLP is built
    assert any("iter" in ln for ln in lines[1:])  # then IPOPT's iterations
    assert "\r" not in proc.stderr


def test_a_missing_warm_start_is_named(tmp_path, capsys):
    from gaussopt.cli import main

    missing = tmp_path / "nosuch"
    assert main(["optimize", "waypoints", "--out", str(tmp_path / "o"), "--warm-start", str(missing)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(missing) in err[0] and "voltages.csv" not in err[0].split(":")[1]


def test_disagreeing_starts_are_a_warning_and_exit_4(tmp_path, capsys, monkeypatch):
    """The command's side of disagreeing starts (their detection is tested in
    test_identify_robust.py): the warning on stderr and in summary.json, exit code 4, and
    the best fit written."""
    import json

    from gaussopt.cli import main
    from gaussopt.estimation.identifier import Identifier

    real = Identifier._starts_report

    def disagreeing(self, runs, best):
        report, _ = real(self, runs, best)
        return {**report, "agree": False}, ["the fit's starts disagree: made up by the test"]

    monkeypatch.setattr(Identifier, "_starts_report", disagreeing)
    path, _ = _short_demo(tmp_path)
    out = tmp_path / "out"
    assert main(["identify", str(path), "--out", str(out), "--no-plots", "--quiet"]) == 4
    err = capsys.readouterr().err
    assert "warning: the fit's starts disagree: made up by the test" in err
    info = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert info["warnings"] == ["the fit's starts disagree: made up by the test"]
    assert info["starts"]["agree"] is False and info["success"] is True
    assert (out / "identified.yaml").is_file()


def test_sigint_to_the_group_stops_the_fit_promptly_and_leaves_no_child(tmp_path):
    """The solve runs in a child process: Ctrl-C (SIGINT to the process group) during the
    iterations ends the command with exit 130, the last iterate written, and no process
    left of the group."""
    import json
    import signal

    from helpers import process_group

    path, _ = _short_demo(tmp_path, rows=801)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "gaussopt", "identify", str(path), "--out", str(out),
                             "--verbose", "--no-plots"], env=subprocess_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        for line in proc.stderr:
            if "iter" in line:  # IPOPT iterates in the child
                t_sig = time.monotonic()
                os.killpg(proc.pid, signal.SIGINT)
                break
        _, err = proc.communicate(timeout=TIMEOUT_S)
        took = time.monotonic() - t_sig
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    assert took < 30.0  # the stop within a second, then the covariance and the files of the iterate
    s = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert s["complete"] is False and s["status"] == "interrupted"
    assert process_group(proc.pid) == []
