"""A full disk (ENOSPC) or a file-size limit (EFBIG) while a run writes its tables is
reported as what it is: exit 3, one line on stderr that names the file and the system's
reason, never "interrupted by the user" (nobody interrupted anything). Through a real full
file system when one can be mounted (root, tmpfs), through a real ``ulimit -f`` in a child,
and through a monkeypatched ``OSError`` in this process."""

from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from gaussopt.cli import main
from gaussopt.output.tables import CsvStream
from gaussopt.problem import default_problem_path
from gaussopt.problem.files import parse_yaml

from helpers import subprocess_env

DURATION_S = 30.0
"""The runs' length: 30,001 rows, several blocks of the table streams, so that a failed
block is seen while the run still steps."""


def _long_problem(tmp_path: Path) -> Path:
    data = parse_yaml(default_problem_path().read_text(encoding="utf-8"))
    data["name"] = "long_turn"
    data["simulation"]["duration"] = DURATION_S
    path = tmp_path / "long_turn.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def _check(err: str, out: Path, reason: str) -> None:
    lines = err.strip().splitlines()
    assert lines and "Traceback" not in err, err
    last = lines[-1]
    assert last.startswith("gaussopt: ") and reason in last and "interrupted" not in last, err
    assert not any("interrupted" in line for line in lines), err
    info = json.loads((out / "summary.json").read_text())
    assert info["complete"] is False and info["status"] == "failed" and reason in info["message"], info
    assert "interrupted" not in info["message"]


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EFBIG])
def test_a_write_failure_during_the_run_is_not_an_interruption(tmp_path, monkeypatch, capsys, code):
    calls = {"n": 0}

    def failing_from_the_second(original):  # a block written whole or as formatted text
        def failing(self, *block):
            calls["n"] += 1
            if calls["n"] >= 2:
                raise OSError(code, os.strerror(code))
            return original(self, *block)

        return failing

    monkeypatch.setattr(CsvStream, "_write_block", failing_from_the_second(CsvStream._write_block))
    monkeypatch.setattr(CsvStream, "_write_text", failing_from_the_second(CsvStream._write_text))
    out = tmp_path / "run"
    assert main(["simulate", str(_long_problem(tmp_path)), "--out", str(out), "--no-plots", "--quiet"]) == 3
    _check(capsys.readouterr().err, out, os.strerror(code))


@pytest.mark.slow
def test_a_file_size_limit_in_a_real_process(tmp_path):
    import resource

    out = tmp_path / "run"
    limit = 1_000_000  # bytes: trajectory.csv of 30 s is about 7 MB

    def small_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    res = subprocess.run([sys.executable, "-m", "gaussopt", "simulate", str(_long_problem(tmp_path)), "--out",
                          str(out), "--no-plots", "--quiet"], capture_output=True, text=True,
                         env=subprocess_env(), timeout=300, preexec_fn=small_files)
    assert res.returncode == 3, res.stderr
    _check(res.stderr, out, os.strerror(errno.EFBIG))


@pytest.fixture()
def small_tmpfs(tmp_path):
    """A real 2 MB tmpfs, or a skip where none can be mounted (not root, no mount)."""
    where = tmp_path / "tmpfs"
    where.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root")
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(where)], capture_output=True)
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {res.stderr.decode(errors='replace').strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", str(where)], capture_output=True)


@pytest.mark.slow
def test_a_real_full_disk(small_tmpfs, tmp_path):
    """The tables fit by the estimate when the run starts; a file written beside them as
    soon as the run has said where it writes fills the disk."""
    out = small_tmpfs / "run"
    problem = _long_problem(tmp_path)
    # --every 20: about 1.75 MB of tables, under the 2 MB of the file system
    child = subprocess.Popen([sys.executable, "-m", "gaussopt", "simulate", str(problem), "--out", str(out),
                              "--every", "20", "--no-plots"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, env=subprocess_env())
    try:
        first = child.stdout.readline()
        assert "->" in first, first
        free = shutil.disk_usage(small_tmpfs).free
        with open(small_tmpfs / "filler", "wb") as fh:  # all but 64 kB
            fh.write(b"\0" * max(0, free - 65536))
        _, err = child.communicate(timeout=300)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == 3, err
    _check(err, out, os.strerror(errno.ENOSPC))
