"""The edges of the command line.

- Ctrl-C and SIGTERM stop ``gaussopt optimize`` at IPOPT's next iteration: real signals
  sent to a real child process, which must end with exit 130, its last iterate on disk and
  ``summary.json`` saying ``"complete": false, "status": "interrupted"``; the iterate is a
  usable warm start. A signal before the first iteration, or during the replay, goes
  through the same handlers in this process.
- A bad ``--out`` of ``optimize`` is refused in one line, exit 2, before the optimiser is
  built.
- The progress lines (a fake clock gives the times they must show), and the line after an
  interruption.
- ``--version``, the top-level help and its examples, ``gaussopt problems``, "did you mean",
  and the bash completion script run by bash, through ``main([...])`` and as the
  installed command.
"""

from __future__ import annotations

import errno
import io
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import tomllib
from pathlib import Path

import numpy as np
import pytest
import yaml

import gaussopt.optimal
from gaussopt.cli import main
from gaussopt.cli.common import LineInPlace, Progress, StopOnSignal, duration_text
from gaussopt.cli.main import EXAMPLES, parser
from gaussopt.output.tables import read_csv
from gaussopt.problem import shipped_problems

from helpers import ROOT, console_script, subprocess_env

CHILD_TIMEOUT_S = 300
"""Cap on one child process, only so that a hang fails instead of blocking the suite."""
INTERVALS = 800
"""Collocation intervals of the interrupted optimisations: an IPOPT iteration then takes
long enough (a tenth of a second or more) that a signal sent after iteration 1 is printed
lands inside the first solve."""
LATE_ITERATIONS = 2
"""How many more IPOPT iterations than the child had printed when the signal was sent
the stopped solve may report: the iteration under way, and the one whose callback stops."""


class _Child(subprocess.Popen):
    """A child process whose stderr is read line by line while it runs; killed if it is
    still there after :data:`CHILD_TIMEOUT_S`, so that a hang fails the test."""

    def __init__(self, cmd: list[str], **env: str):
        super().__init__(cmd, env=subprocess_env(**env), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, bufsize=1)
        self._watchdog = threading.Timer(CHILD_TIMEOUT_S, self.kill)
        self._watchdog.start()

    def finish(self) -> subprocess.CompletedProcess:
        """The rest of its output (read through the same buffers) once it has ended."""
        err = self.stderr.read()
        out = self.stdout.read()
        self.wait()
        return subprocess.CompletedProcess(self.args, self.returncode, out, err)

    def __exit__(self, *exc):
        self._watchdog.cancel()
        if self.poll() is None:
            self.kill()
        return super().__exit__(*exc)


def _lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip()]


def _no_temporaries(folder: Path) -> bool:
    return not [p for p in folder.iterdir() if p.name.startswith(".")]


# ---- item 1 and 12: Ctrl-C and SIGTERM stop optimize -------------------------------------


def _interrupt_optimize(out: Path, signals: tuple[int, ...]) -> tuple[subprocess.CompletedProcess, int]:
    """Start ``optimize figure_eight`` in a child, wait until it has printed IPOPT's
    iteration 1 of the first solve, send ``signals`` (a few ms apart) and collect it.
    Returns the finished process and the last iteration number it had printed."""
    cmd = [sys.executable, "-m", "gaussopt", "optimize", "figure_eight", "--intervals", str(INTERVALS),
           "--out", str(out), "--verbose", "--no-plots"]
    seen, head = -1, []
    with _Child(cmd) as proc:
        while True:
            line = proc.stderr.readline()
            if not line:
                break
            head.append(line)
            m = re.match(r"\s*iter\s+(\d+)", line)
            if m:
                seen = int(m.group(1))
                if seen >= 1:
                    break
        assert seen >= 1, "".join(head)
        for k, sig in enumerate(signals):
            if k:
                try:
                    proc.wait(timeout=0.02)
                except subprocess.TimeoutExpired:
                    pass
            if proc.poll() is None:
                proc.send_signal(sig)
        done = proc.finish()
    done.stderr = "".join(head) + done.stderr
    return done, seen


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_optimize_at_the_next_iteration_and_keeps_the_iterate(tmp_path, sig):
    out = tmp_path / "fig8"
    proc, seen = _interrupt_optimize(out, (sig,))
    assert proc.returncode == 130, proc.stderr[-2000:]
    err = proc.stderr
    assert "Traceback" not in err and "KeyboardInterruptException" not in err
    assert "IPOPT failed" not in err and "hint" not in err  # not dressed up as a physical failure
    assert [ln for ln in _lines(err) if ln.startswith("gaussopt:")][-1].startswith("gaussopt: interrupted in stage 1")
    info = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert info["complete"] is False and info["status"] == "interrupted" and info["success"] is False
    assert info["ipopt_status"] == "User_Requested_Stop"
    # the solve stopped at once: the first stage, a step or two after the signal, and no second stage
    assert len(info["stages"]) == 1 and info["stages"][0]["status"] == "interrupted"
    assert seen <= info["iterations"] <= seen + LATE_ITERATIONS
    assert info["replay_max_deviation_m"] is None  # no replay of an unfinished iterate
    traj, knots, reac = (read_csv(out / f) for f in ("trajectory.csv", "voltages.csv", "reactions.csv"))
    assert len(traj["t"]) == len(reac["t"]) == INTERVALS * 4 + 1  # Legendre 3: the start and 3 points per interval, the end
    assert knots["t"].size == INTERVALS + 1 and np.all(np.isfinite(knots["U1"]))
    assert _no_temporaries(out)


@pytest.mark.slow
def test_the_interrupted_iterate_is_a_warm_start(tmp_path):
    out = tmp_path / "stopped"
    proc, _ = _interrupt_optimize(out, (signal.SIGINT,))
    assert proc.returncode == 130, proc.stderr[-2000:]
    again = tmp_path / "resumed"
    assert main(["optimize", "figure_eight", "--intervals", str(INTERVALS), "--warm-start", str(out),
                 "--out", str(again), "--no-plots", "--quiet"]) == 0
    info = json.loads((again / "summary.json").read_text(encoding="utf-8"))
    assert info["complete"] is True and info["success"] is True and info["status"] == "Solve_Succeeded"


@pytest.mark.slow
def test_two_signals_still_end_as_interrupted(tmp_path):
    """The second Ctrl-C raises inside IPOPT or its callback, where CasADi catches it: the
    run must still end as interrupted (not start the next stage, not exit 0 or 3)."""
    out = tmp_path / "twice"
    proc, _ = _interrupt_optimize(out, (signal.SIGINT, signal.SIGINT))
    assert proc.returncode == 130, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr and "IPOPT failed" not in proc.stderr
    if (out / "summary.json").exists():  # the second signal may also land while the files are written
        info = json.loads((out / "summary.json").read_text(encoding="utf-8"))
        assert info["complete"] is False and info["status"] == "interrupted" and len(info["stages"]) == 1
    assert _no_temporaries(out)


@pytest.mark.slow
def test_a_signal_while_the_nlp_is_built_writes_nothing(tmp_path, monkeypatch, capsys):
    real = gaussopt.optimal.Optimizer

    class SignalledDuringBuild(real):
        def __init__(self, *args, **kw):
            super().__init__(*args, **kw)
            os.kill(os.getpid(), signal.SIGTERM)  # through the command's own handler

    monkeypatch.setattr(gaussopt.optimal, "Optimizer", SignalledDuringBuild)
    out = tmp_path / "never"
    assert main(["optimize", "lane_change", "--out", str(out), "--quiet"]) == 130
    err = _lines(capsys.readouterr().err)
    assert err == ["gaussopt: interrupted before the first IPOPT iteration; nothing written"]
    assert not out.exists()


@pytest.mark.slow
def test_a_signal_during_the_replay_marks_the_result_interrupted(tmp_path, monkeypatch, capsys):
    real = gaussopt.optimal.Optimizer.replay

    def replay(self, result, *args, **kw):
        os.kill(os.getpid(), signal.SIGINT)  # the simulator polls the stop between its steps
        return real(self, result, *args, **kw)

    monkeypatch.setattr(gaussopt.optimal.Optimizer, "replay", replay)
    out = tmp_path / "replay"
    assert main(["optimize", "lane_change", "--out", str(out), "--no-plots", "--quiet"]) == 130
    assert "interrupted during the replay" in capsys.readouterr().err
    info = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert info["complete"] is False and info["status"] == "interrupted"
    assert info["ipopt_status"] == "Solve_Succeeded"  # the solve itself had finished
    assert info["replay_success"] is False and "interrupted" in info["replay_message"]


# ---- items 6 and 13 for optimize: a bad --out, found before the work ----------------------


def _blocked_out(tmp_path: Path, case: str, monkeypatch) -> Path:
    if case == "file":
        (tmp_path / "taken").write_text("x")
        return tmp_path / "taken"
    if case == "under-a-file":
        (tmp_path / "taken").write_text("x")
        return tmp_path / "taken" / "out"
    if case == "proc":
        return Path("/proc/gaussopt-no-such-place/out")
    # a read-only file system, by fault injection (the tests may run as root, whom
    # permission bits do not stop): creating a file in the folder fails with EROFS
    target = tmp_path / "readonly"
    real = __import__("tempfile").mkstemp

    def mkstemp(*args, dir=None, **kw):  # noqa: A002 - tempfile's own name
        if dir is not None and Path(dir) == target:
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(target))
        return real(*args, dir=dir, **kw)

    monkeypatch.setattr("tempfile.mkstemp", mkstemp)
    return target


@pytest.mark.parametrize("case", ["file", "under-a-file", "proc", "read-only"])
def test_optimize_refuses_a_bad_out_before_the_work(tmp_path, monkeypatch, capsys, case):
    out = _blocked_out(tmp_path, case, monkeypatch)

    def never(*args, **kw):
        raise AssertionError("the optimiser was built before --out was checked")

    monkeypatch.setattr(gaussopt.optimal, "Optimizer", never)
    assert main(["optimize", "lane_change", "--out", str(out), "--quiet"]) == 2
    err = _lines(capsys.readouterr().err)
    assert len(err) == 1 and str(out) in err[0] and "Traceback" not in err[0], err
    if case == "read-only":
        assert os.strerror(errno.EROFS) in err[0]


# ---- item 8: progress ----------------------------------------------------------------------


class Clock:
    """A clock the test moves by hand [s]."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_progress_on_a_terminal_shows_elapsed_rate_and_time_left():
    clock, out = Clock(), io.StringIO()
    show = Progress("simulating", out, tty=True, clock=clock, duration=60.0)
    clock.now += 3.0
    show(0.25)  # 15 s simulated in 3 s: 5x real time, 9 s left at that rate
    text = out.getvalue()
    assert text.startswith("\r  simulating  25.0 %")
    assert "t = 15 of 60 s" in text and "3.0 s elapsed" in text and "5x real time" in text
    assert "about 9.0 s left" in text and "\n" not in text
    clock.now += 9.0
    show(1.0)
    assert out.getvalue().endswith("\n") and "left" not in out.getvalue().split("\r")[-1]


def test_progress_on_a_pipe_is_a_line_every_interval():
    clock, out = Clock(), io.StringIO()
    show = Progress("runs", out, tty=False, clock=clock, interval=5.0)
    for done in range(1, 201):  # 200 runs at 10 per second: 20 s
        clock.now = 100.0 + done / 10
        show.count(done, 200, "runs")
    lines = out.getvalue().splitlines()
    # at 5, 10, 15 s, and the last one at the end
    assert len(lines) == 4 and all("\r" not in ln for ln in lines)
    assert lines[0].startswith("  runs 50/200 runs (25 %), 5.0 s elapsed, 10 runs/s, about 15 s left")
    assert lines[-1].startswith("  runs 200/200 runs (100 %), 20 s elapsed")


def test_a_short_run_on_a_pipe_prints_nothing():
    clock, out = Clock(), io.StringIO()
    show = Progress("simulating", out, tty=False, clock=clock, interval=5.0)
    for k in range(1, 11):
        clock.now += 0.1
        show(k / 10)
    assert out.getvalue() == ""


def test_an_interrupted_line_says_so_and_ends_the_line(tmp_path):
    clock, out = Clock(), io.StringIO()
    with StopOnSignal() as stop:
        show = Progress("simulating", out, tty=True, clock=clock)
        clock.now += 2.0
        show(0.432)
        os.kill(os.getpid(), signal.SIGINT)  # the terminal echoes ^C after the line
        assert stop()
    old, last = out.getvalue().split("\r")[1:]
    assert last.startswith("  simulating: interrupted at 43.2 % after 2.0 s") and last.endswith("\n")
    assert len(last.rstrip("\n")) >= len(old) + 2  # the old line and the echoed ^C are blanked out


def test_the_optimizer_line_names_its_stage_once():
    out = io.StringIO()
    show = LineInPlace(out)
    show("  stage 2: friction sign width 0.01 rad/s, start: warm (primal and dual)")
    show("  iter    3  objective  3.0e-01  max violation 1.0e-05     0.50 s")
    last = out.getvalue().split("\r")[-1]
    assert last.count("stage") == 1 and last.startswith("  optimizing: stage 2, iter 3 objective")
    show.close("interrupted")
    assert out.getvalue().split("\r")[-1].startswith("  optimizing: interrupted at stage 2, iter 3 after")


def test_duration_text():
    assert [duration_text(s) for s in (0.04, 9.96, 12.4, 185.0, 7380.0)] == [
        "0.0 s", "10.0 s", "12 s", "3 min 05 s", "2 h 03 min"]


@pytest.mark.slow
def test_a_piped_simulation_shows_progress_and_ends_interrupted(tmp_path):
    """A run piped to a file: a progress line every interval (0.2 s here), then a last
    line that says it was interrupted, and the command's own message."""
    tree = yaml.safe_load((ROOT / "src/gaussopt/problems/stick_breakaway.yaml").read_text())
    tree["simulation"] = {"duration": 600.0, "dt": 0.001}
    prob = tmp_path / "long.yaml"
    prob.write_text(yaml.safe_dump(tree), encoding="utf-8")
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "gaussopt", "simulate", str(prob), "--out", str(out), "--no-plots"]
    with _Child(cmd, GAUSSOPT_PROGRESS_INTERVAL="0.2") as proc:
        first = proc.stderr.readline()
        second = proc.stderr.readline()
        proc.send_signal(signal.SIGINT)
        done = proc.finish()
    rest = done.stderr
    assert done.returncode == 130, first + second + rest
    for line in (first, second):
        assert re.match(r"  simulating +\d+\.\d %, .* elapsed", line), line
    lines = _lines(rest)
    assert re.match(r"  simulating: interrupted at \d+\.\d % after", lines[-2]), lines
    assert lines[-1].startswith("gaussopt: interrupted at t = ")


# ---- item 9: the command line explains itself ---------------------------------------------


def _version_in_pyproject() -> str:
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["version"]


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out == f"gaussopt {_version_in_pyproject()}\n"


def test_top_level_help_says_what_the_tool_does_and_every_example_parses(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    assert "Thin" not in text and "Gauss's principle of least constraint" in text
    for command in ("simulate", "optimize", "validate", "problems", "report", "animate", "completion"):
        assert re.search(rf"^\s+{command}\b", text, re.M), command
    assert "examples:" in text and "Exit codes: 0 ok, 2 bad input, 3" in text
    for line, _ in EXAMPLES:
        words = shlex.split(line)
        if words[0] == "eval":
            words = shlex.split(re.search(r"\$\((.*)\)", line).group(1))
        assert words[0] == "gaussopt"
        args = parser().parse_args(words[1:])  # a usage error would exit 2 here
        assert text.count(line) == 1 and callable(args.handler)


def _listed(out: str) -> dict[str, str]:
    rows = _lines(out)[1:]
    return {r.split()[0]: r for r in rows}


def test_problems_lists_every_shipped_problem_and_what_it_is_for(capsys):
    assert main(["problems"]) == 0
    listed = _listed(capsys.readouterr().out)
    paths = shipped_problems()
    assert sorted(listed) == sorted(p.stem for p in paths)
    for p in paths:
        tree = yaml.safe_load(p.read_text(encoding="utf-8"))
        kind = next((c for c, key in (("identify", "identify"), ("track", "control"),
                                      ("optimize", "target")) if key in tree), "simulate")
        assert listed[p.stem].split()[1] == kind, listed[p.stem]
    assert "the seed paper's scenario" in listed["seed_turn"]
    assert main(["validate", "--list"]) == 0
    assert sorted(_listed(capsys.readouterr().out)) == sorted(listed)


@pytest.mark.parametrize("argv, hint", [
    (["simulate", "seed_trun"], "seed_turn"),
    (["optimize", "figure_eigth"], "figure_eight"),
    (["validate", "lane_chnge"], "lane_change"),
    (["simulate", "zzzzzz"], None),
])
def test_a_mistyped_problem_name_gets_a_suggestion(tmp_path, capsys, monkeypatch, argv, hint):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = _lines(capsys.readouterr().err)
    assert len(err) == 1 and argv[1] in err[0]
    if hint is None:
        assert "did you mean" not in err[0]
    else:
        assert err[0].endswith(f"did you mean `{hint}`?")
    assert not (tmp_path / "runs").exists()


def _bash() -> str:
    exe = shutil.which("bash")
    assert exe, "bash runs the completion script"
    return exe


def _complete(script: str, words: list[str], cwd: Path) -> list[str]:
    """What the completion function offers for the last of ``words`` (bash)."""
    line = " ".join(shlex.quote(w) for w in words)
    prog = (f"{script}\nCOMP_WORDS=({line}); COMP_CWORD={len(words) - 1}; _gaussopt; "
            'printf "%s\\n" "${COMPREPLY[@]}"\n')
    proc = subprocess.run([_bash(), "--norc", "--noprofile", "-c", prog], cwd=cwd, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return _lines(proc.stdout)


def test_bash_completion(tmp_path, capsys):
    assert main(["completion", "bash"]) == 0
    script = capsys.readouterr().out
    (tmp_path / "runs_here").mkdir()
    (tmp_path / "mine.yaml").write_text("name: mine\n")
    assert _complete(script, ["gaussopt", "sim"], tmp_path) == ["simulate"]
    assert _complete(script, ["gaussopt", "simulate", "seed_t"], tmp_path) == ["seed_turn"]
    assert "mine.yaml" in _complete(script, ["gaussopt", "validate", "m"], tmp_path)
    assert _complete(script, ["gaussopt", "optimize", "--sch"], tmp_path) == ["--scheme"]
    assert _complete(script, ["gaussopt", "optimize", "figure_eight", "--scheme", "ra"], tmp_path) == ["radau"]
    assert _complete(script, ["gaussopt", "report", "runs_"], tmp_path) == ["runs_here"]
    assert _complete(script, ["gaussopt", "simulate", "--out", "runs_"], tmp_path) == ["runs_here"]
    assert main(["completion", "zsh"]) == 0
    assert "bashcompinit" in capsys.readouterr().out


def test_the_installed_command(tmp_path):
    exe = console_script()

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([exe, *args], cwd=tmp_path, env=subprocess_env(), capture_output=True, text=True,
                              timeout=CHILD_TIMEOUT_S)

    proc = run("--version")
    assert proc.returncode == 0 and proc.stdout == f"gaussopt {_version_in_pyproject()}\n"
    proc = run("problems")
    assert proc.returncode == 0 and sorted(_listed(proc.stdout)) == sorted(p.stem for p in shipped_problems())
    proc = run("simulate", "seed_trun")
    assert proc.returncode == 2 and _lines(proc.stderr)[-1].endswith("did you mean `seed_turn`?")
    proc = run("completion", "bash")
    assert proc.returncode == 0
    assert _complete(proc.stdout, ["gaussopt", "optimize", "lane_"], tmp_path) == ["lane_change"]
    (tmp_path / "taken").write_text("x")
    proc = run("optimize", "lane_change", "--out", "taken")
    assert proc.returncode == 2 and len(_lines(proc.stderr)) == 1 and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_sigterm_stops_animate_without_a_partial_file(tmp_path):
    """animate does not poll for a stop: SIGTERM raises as Ctrl-C does, the atomic write
    removes its temporary file, and the command exits 130."""
    run = tmp_path / "run"
    assert main(["simulate", "straight", "--out", str(run), "--no-plots", "--quiet"]) == 0
    cmd = [sys.executable, "-m", "gaussopt", "animate", str(run), "--max-frames", "2000", "--fps", "50"]
    with _Child(cmd) as proc:
        while proc.poll() is None and not list(run.glob(".animation.gif.*")):
            threading.Event().wait(0.05)  # until the frames are being written
        proc.send_signal(signal.SIGTERM)
        done = proc.finish()
    assert done.returncode == 130, done.stderr
    assert _lines(done.stderr) == ["gaussopt: interrupted"]
    assert not (run / "animation.gif").exists() and _no_temporaries(run)


@pytest.mark.slow
def test_the_edges_benchmark_runs(tmp_path):
    """``scripts/bench_edges.py --quick`` runs and writes its rows (no speed is asserted:
    the figures are in the README, measured by the script)."""
    out = tmp_path / "edges.json"
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_edges.py"), "--quick", "--sections",
                           "interrupt", "--json", str(out)], env=subprocess_env(), capture_output=True, text=True,
                          timeout=CHILD_TIMEOUT_S, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = json.loads(out.read_text())["interrupt"]
    assert [r["intervals"] for r in rows] == [100] and rows[0]["iteration_s"] > 0
    assert "| N | one iteration [s] | signal to exit [s] |" in proc.stdout
