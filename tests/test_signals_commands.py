"""Every command stopped by a real signal, as a user stops it: the command in a subprocess of
its own session, Ctrl-C (SIGINT to the whole process group) or ``kill`` (SIGTERM to the
command alone), at the start (while the library loads), in the middle of the work and
while the outputs are written.

Each must end with exit 130 (or 0, when the result was already in place: the late-signal
rule of docs/reference/exit_codes.md), print no traceback, leave no process behind, leave
the earlier complete result in its output folder byte-identical, and mark what it wrote
``"complete": false`` (or, for ``spectra``, ``report`` and ``animate``, leave nothing).

The moments are found by polling, not by fixed sleeps: "start" once the command's own
SIGTERM handler is set (``/proc/PID/status``), "middle" at its first progress line (or,
for the commands that print none, once it reads its input), "writing" once a file appears
in the folder being written.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from helpers import alive, descendants, process_group, subprocess_env

pytestmark = pytest.mark.slow  # commands in child processes, stopped by real signals

FORBIDDEN = ("Traceback", "Fatal Python error", "KeyboardInterrupt", "Exception ignored")
MOMENTS = ("start", "middle", "writing")
HOWS = ("ctrl-c", "sigterm")


def _tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    """The problems, stretched so that each command works for several seconds, a run folder
    (for report, animate) and a long reactions table (for spectra)."""
    from gaussopt.cli import main
    from gaussopt.problem import resolve_problem

    base = tmp_path_factory.mktemp("signal_inputs")

    def stretched(name: str, duration: float) -> Path:
        data = yaml.safe_load(resolve_problem(name).read_text())
        data["name"] = f"{name}_long"
        if "simulation" in data and "duration" in data["simulation"]:
            data["simulation"]["duration"] = duration
        path = base / f"{name}_long.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        return path

    out = {"seed_turn": stretched("seed_turn", 30.0), "rough_road": stretched("rough_road", 20.0)}
    run = base / "run"
    assert main(["simulate", "seed_turn", "--out", str(run), "--quiet"]) == 0
    out["run"] = run
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    table = base / "table"
    table.mkdir()
    n = 3_000_000  # white noise: many seconds of counting
    rng = np.random.default_rng(0)
    pq.write_table(pa.table({"t": np.arange(n) * 1e-3, "N1": rng.normal(size=n), "N2": rng.normal(size=n)}),
                   table / "reactions.parquet")
    out["table"] = table
    return out


def _command(name: str, inputs: dict[str, Path], out: Path) -> list[str]:
    return {
        "simulate": ["simulate", str(inputs["seed_turn"]), "--out", str(out)],
        "simulate-runs": ["simulate", str(inputs["rough_road"]), "--runs", "40", "--workers", "2", "--seed", "3",
                          "--out", str(out)],
        "optimize": ["optimize", "waypoints", "--out", str(out)],
        "track": ["track", "track_rough", "--out", str(out)],
        "track-runs": ["track", "track_rough", "--runs", "4", "--workers", "2", "--seed", "3", "--out", str(out)],
        "identify": ["identify", "identify_demo", "--out", str(out)],
        "spectra": ["spectra", str(out), "--reactions", "N1,N2"],
        "report": ["report", str(out)],
        "animate": ["animate", str(out), "--max-frames", "400"],
    }[name]


RESULT_COMMANDS = ("simulate", "simulate-runs", "optimize", "track", "track-runs", "identify")
IN_FOLDER = ("spectra", "report", "animate")


def _caught(pid: int, sig: int) -> bool:
    """Whether process ``pid`` has a handler for ``sig`` (its SigCgt mask)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) >> (sig - 1) & 1)
    except OSError:
        pass
    return False


def _reads(pid: int, name: str) -> bool:
    fds = Path(f"/proc/{pid}/fd")
    try:
        return any(os.readlink(fd).endswith(name) for fd in fds.iterdir())
    except OSError:
        return False


class _Stderr:
    """The command's stderr, read by a thread as it comes."""

    def __init__(self, proc: subprocess.Popen):
        self.lines: list[str] = []
        self.thread = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self.thread.start()

    def _read(self, proc):
        for line in proc.stderr:
            self.lines.append(line)

    def progress(self) -> bool:
        return any(line.startswith("  ") and any(c.isdigit() for c in line) for line in self.lines)

    def text(self) -> str:
        self.thread.join(30)
        return "".join(self.lines)


def _writing(name: str, where: Path) -> bool:
    """Whether the command has begun to write its outputs (a file in the folder being
    written, or the hidden file of an atomic write)."""
    if name in RESULT_COMMANDS:
        parts = list(where.parent.glob(f".{where.name}.partial-*"))
        late = {"simulate": ("*.png",), "simulate-runs": ("runs.csv", "*.png"), "optimize": ("*.csv", "*.png"),
                "track": ("*.png",), "track-runs": ("ensemble*.csv", "*.png"),
                "identify": ("*.csv", "*.png")}[name]
        return any(any(p.glob(g)) for p in parts for g in late)
    if name == "spectra":
        return any(p.is_dir() and any(p.iterdir()) for p in where.glob(".spectra.partial-*"))
    return any(where.glob(".report*.tmp*")) or any(where.glob(".animation*.tmp*"))


def _wait_for(moment: str, name: str, proc: subprocess.Popen, err: _Stderr, where: Path, seen: set[int]) -> bool:
    """Poll until ``moment`` (False if the command ended first)."""
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and proc.poll() is None:
        seen.update(descendants(proc.pid))
        if moment == "start" and _caught(proc.pid, signal.SIGTERM):
            return True
        if moment == "middle":
            if name == "spectra" and _reads(proc.pid, "reactions.parquet"):
                return True
            if name in ("report",) and _caught(proc.pid, signal.SIGTERM) and (where / "summary.json").exists():
                return True
            if name not in ("spectra", "report") and err.progress():
                return True
        if moment == "writing" and _writing(name, where):
            return True
        time.sleep(0.01)
    return False


def _earlier_result(out: Path) -> dict[str, bytes]:
    out.mkdir(parents=True)
    (out / "summary.json").write_text(json.dumps({"kind": "simulation", "complete": True}) + "\n")
    (out / "trajectory.csv").write_text("t,x\n0,0\n")
    (out / "notes.txt").write_text("the user's own notes\n")
    return _tree(out)


def _check_no_process_left(pgid: int, seen: set[int]) -> None:
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and (any(alive(p) for p in seen) or any(alive(p) for p in process_group(pgid))):
        time.sleep(0.1)
    assert not [p for p in seen if alive(p)]
    assert not [p for p in process_group(pgid) if alive(p)]


def _check_outputs(name: str, code: int, out: Path, before: dict[str, bytes]) -> None:
    parent = out.parent
    assert not list(parent.glob(f".{out.name}.partial-*")), "a partial folder was left"
    if name in RESULT_COMMANDS:
        if code == 130:
            assert _tree(out) == before  # the earlier complete result, byte-identical
            for folder in parent.glob(f"{out.name}.incomplete-*"):
                docs = [folder / d for d in ("summary.json", "ensemble.json") if (folder / d).is_file()]
                assert docs, f"{folder} has no summary.json or ensemble.json"
                assert all(json.loads(d.read_text())["complete"] is False for d in docs)
        else:  # in place before the signal: complete, the earlier result moved aside whole
            aside = list(parent.glob(f"{out.name}.previous-*"))
            assert len(aside) == 1 and _tree(aside[0]) == before
            doc = out / ("ensemble.json" if name.endswith("-runs") else "summary.json")
            assert json.loads(doc.read_text())["complete"] is True
    else:
        assert not [p for p in out.iterdir() if p.name.startswith(".")], "a hidden file was left"
        if code == 130:
            assert _tree(out) == before
        if name == "spectra":
            assert not list(out.glob("spectra.previous-*")) or code == 0


def _run(name: str, moment: str, how: str, inputs: dict[str, Path], tmp_path: Path) -> None:
    import shutil

    if name in RESULT_COMMANDS:
        out = tmp_path / "out"
        before = _earlier_result(out)
    else:
        out = tmp_path / "folder"
        shutil.copytree(inputs["table" if name == "spectra" else "run"], out)
        before = _tree(out)
    env = subprocess_env(GAUSSOPT_PROGRESS_INTERVAL="0.05")
    proc = subprocess.Popen([sys.executable, "-m", "gaussopt", *_command(name, inputs, out)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    err = _Stderr(proc)
    seen: set[int] = set()
    try:
        reached = _wait_for(moment, name, proc, err, out, seen)
        if reached:
            seen.update(descendants(proc.pid))
            if how == "ctrl-c":
                os.killpg(proc.pid, signal.SIGINT)
            else:
                proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout=120)
    except BaseException:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        raise
    text = err.text()
    if not reached:  # the command was over before the moment came: it must have ended whole
        assert code == 0 and not [w for w in FORBIDDEN if w in text], (name, moment, code, text[-300:])
        _check_no_process_left(proc.pid, seen)
        return
    assert code in ((130, 0) if moment == "writing" or name in IN_FOLDER else (130,)), (code, text)
    assert not [w for w in FORBIDDEN if w in text], text
    messages = [line for line in text.splitlines() if line.startswith("gaussopt:")]
    assert len([m for m in messages if "note:" not in m]) <= 1, text
    if code == 130:
        assert any("interrupted" in m for m in messages), text
    _check_no_process_left(proc.pid, seen)
    _check_outputs(name, code, out, before)


@pytest.mark.parametrize("how", HOWS)
@pytest.mark.parametrize("moment", MOMENTS)
@pytest.mark.parametrize("name", RESULT_COMMANDS)
def test_a_signal_stops_a_command_cleanly(inputs, tmp_path, name, moment, how):
    _run(name, moment, how, inputs, tmp_path)


@pytest.mark.parametrize("how", HOWS)
@pytest.mark.parametrize("name, moment", [(n, m) for n in IN_FOLDER for m in MOMENTS
                                          if (n, m) != ("report", "writing")])  # report writes one file at its end
def test_a_signal_leaves_the_folder_read_as_it_was(inputs, tmp_path, name, moment, how):
    _run(name, moment, how, inputs, tmp_path)


@pytest.mark.parametrize("delay", [0.0, 0.02, 0.05, 0.1, 0.2, 0.4])
def test_ctrl_c_while_a_worker_starts_is_one_clean_line(inputs, tmp_path, delay):
    """SIGINT to the group just as the first worker's interpreter starts (its site import,
    the unpickling of its task): one line on stderr, exit 130, no worker left."""
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "gaussopt", *_command("simulate-runs", inputs, out), "--no-plots"],
                            env=subprocess_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    seen: set[int] = set()
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None and not seen:
        seen.update(descendants(proc.pid))
        time.sleep(0.002)
    time.sleep(delay)
    seen.update(descendants(proc.pid))
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("gaussopt: interrupted"), err
    _check_no_process_left(proc.pid, seen)


@pytest.mark.parametrize("how", HOWS)
def test_a_signal_while_the_library_loads_is_one_clean_line(inputs, tmp_path, how):
    """A Ctrl-C or SIGTERM at moments spread over the loading of the library (NumPy, CasADi
    and the command modules, from the console entry's SIGTERM handler on): each ends with
    exit 130 and the one line, never inside a compiled module's initialisation (an import
    error, or the interpreter ended by the signal itself with -2, as CPython does under
    ``python -m`` after a KeyboardInterrupt ended a string ``exec`` such as a dataclass's)."""
    data = yaml.safe_load(inputs["seed_turn"].read_text())
    data["simulation"]["duration"] = 600.0  # seconds of work after the load, however fast the steps
    long = tmp_path / "seed_turn_600s.yaml"
    long.write_text(yaml.safe_dump(data, sort_keys=False))
    for delay in np.linspace(0.0, 0.6, 13):  # the later ones land in the run: the same one line
        out = tmp_path / f"out{delay:.2f}"
        proc = subprocess.Popen([sys.executable, "-m", "gaussopt", "simulate", str(long), "--out", str(out),
                                 "--no-plots"],
                                env=subprocess_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None and not _caught(proc.pid, signal.SIGTERM):
            time.sleep(0.002)
        time.sleep(delay)
        if how == "ctrl-c":
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
        lines = [line for line in err.splitlines() if line.strip()]
        assert proc.returncode == 130, (delay, proc.returncode, err)
        assert len(lines) == 1 and lines[0].startswith("gaussopt: interrupted"), (delay, err)
