"""Run folders of ``simulate`` that survive faults:

- a signal whenever it lands (the stepping, the reactions, the tables, the figures, the
  summary) leaves a folder with its summary: ``"complete": false``, ``"status":
  "interrupted"``, the tables whole and of one length, no temporary file, exit 130;
- a bad ``--out`` is one line and exit 2, before any work;
- a full disk (a fault-injected writer, and a real small tmpfs when one can be mounted) is
  one line naming the file and the free space, no temporary file left, exit 3, and a
  ``summary.json`` that marks the run incomplete.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from gaussopt.cli import main
from gaussopt.output import atomic, tables
from gaussopt.output.tables import read_table

from helpers import subprocess_env

TIMEOUT_S = 300
"""Cap of one child process (a hang fails instead of blocking CI)."""


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def _summary(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text(encoding="utf-8"))


def _assert_interrupted_folder(out: Path, all_rows: int | None = None) -> dict:
    s = _summary(out)
    assert s["complete"] is False and s["status"] == "interrupted", s["status"]
    assert _hidden(out) == []
    tr, rc = read_table(out, "trajectory"), read_table(out, "reactions")
    assert len(tr["t"]) == len(rc["t"]) == s["rows"] >= 1
    np.testing.assert_array_equal(tr["t"], rc["t"])
    if all_rows is not None:
        assert s["rows"] == all_rows
    return s


# ---- signals, in process: sent at a chosen moment ---------------------------------------------


def _kill_self(sig):
    os.kill(os.getpid(), sig)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("moment", ["stepping", "reactions", "tables", "figures", "summary"])
def test_a_signal_whenever_it_lands_leaves_the_summary(tmp_path, monkeypatch, capsys, sig, moment):
    """The signal is sent by the process to itself at the start of: a block's handling while
    the run steps (a 20 s run: 3 blocks), the reactions of the last block (all steps done,
    "just after simulating 100 %"), the closing of the tables, the figures, the final
    summary's write."""
    from gaussopt.simulation import result as result_mod

    duration = 20.0 if moment == "stepping" else 5.0
    tree_path = tmp_path / "p.yaml"
    import yaml

    from gaussopt.problem import resolve_problem

    tree = yaml.safe_load(Path(resolve_problem("seed_turn")).read_text())
    tree["simulation"] = {"duration": duration, "dt": 0.001}
    tree_path.write_text(yaml.safe_dump(tree))
    fired = []

    def once():
        if not fired:
            fired.append(True)
            _kill_self(sig)

    if moment == "stepping":
        real = result_mod.RunWriter.add

        def add(self, block):
            once()
            return real(self, block)

        monkeypatch.setattr(result_mod.RunWriter, "add", add)
    elif moment == "reactions":
        real = result_mod.reaction_columns

        def reactions(sim, block):
            if block.t[-1] >= duration - 1e-9:
                once()
            return real(sim, block)

        monkeypatch.setattr(result_mod, "reaction_columns", reactions)
    elif moment == "tables":
        real = tables.TableStream.close

        def close(self):
            once()
            return real(self)

        monkeypatch.setattr(tables.TableStream, "close", close)
    elif moment == "figures":  # (drawn by the figure process, or here where it cannot fork)
        real = result_mod.RunWriter._draw

        def draw(self, columns):
            once()
            return real(self, columns)

        monkeypatch.setattr(result_mod.RunWriter, "_draw", draw)
    else:
        real = result_mod.write_json
        calls = []

        def write_json(path, obj):
            calls.append(path)
            if len(calls) == 2:  # the final summary (the first is written at the start)
                once()
            return real(path, obj)

        monkeypatch.setattr(result_mod, "write_json", write_json)
    out = tmp_path / "o"
    code = main(["simulate", str(tree_path), "--out", str(out)])
    err = capsys.readouterr().err
    assert fired and code == 130, err
    assert "Traceback" not in err and "interrupted" in err
    s = _assert_interrupted_folder(out, None if moment == "stepping" else 5001)
    if moment == "stepping":
        assert 1 <= s["rows"] < 20001
    if moment in ("stepping", "reactions"):  # asked to stop before the figures
        assert not (out / "path.png").exists()
    if moment == "tables":  # handed to the figure process with the last row (if it forked): whole
        for name in ("path.png", "speeds.png", "electrical.png"):
            if (out / name).exists():
                data = (out / name).read_bytes()
                assert data.startswith(b"\x89PNG\r\n\x1a\n") and data.endswith(b"IEND\xaeB`\x82"), name
    if moment == "figures":
        assert (out / "path.png").is_file()  # the figures begun are finished


SELF_SIGNAL_CHILD = textwrap.dedent(r"""
    import os, signal, sys
    from gaussopt.simulation import result
    real = result.write_json
    calls = []
    def write_json(path, obj):
        calls.append(path)
        if len(calls) == 2:  # the final summary.json
            os.kill(os.getpid(), signal.SIGINT)
        return real(path, obj)
    result.write_json = write_json
    from gaussopt.cli import main
    sys.exit(main(sys.argv[1:]))
""")


@pytest.mark.slow
def test_sigint_during_the_summary_write_in_a_real_process(tmp_path):
    """A real process that receives SIGINT while it writes its final summary.json."""
    out = tmp_path / "o"
    proc = subprocess.run([sys.executable, "-c", SELF_SIGNAL_CHILD, "simulate", "seed_turn", "--out",
                           str(out), "--no-plots"], env=subprocess_env(), capture_output=True, text=True, timeout=TIMEOUT_S)
    assert proc.returncode == 130, proc.stderr
    assert "Traceback" not in proc.stderr
    _assert_interrupted_folder(out, 5001)


@pytest.mark.slow
def test_sigint_after_the_tables_in_a_real_process(tmp_path):
    """SIGINT sent from outside once both tables are in place (the run is drawing its
    figures or writing its summary): the summary says interrupted, exit 130."""
    import yaml

    from gaussopt.problem import resolve_problem

    tree = yaml.safe_load(Path(resolve_problem("seed_turn")).read_text())
    tree["simulation"] = {"duration": 30.0, "dt": 0.001}
    p = tmp_path / "p.yaml"
    p.write_text(yaml.safe_dump(tree))
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "gaussopt", "simulate", str(p), "--out", str(out)],
                            env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + TIMEOUT_S
    while time.time() < deadline and proc.poll() is None:
        # the run writes beside its folder and puts the result in place whole at the end
        writing = [q for q in tmp_path.iterdir() if q.name.startswith(".o.partial-")]
        names = {q.name for q in writing[0].iterdir()} if writing else set()
        tables_open = [n for n in names if n.startswith((".trajectory.csv.", ".reactions.csv."))]
        if {"trajectory.csv", "reactions.csv"} <= names and not tables_open:
            break  # the tables are renamed: the figures are being drawn
        time.sleep(0.005)
    assert proc.poll() is None, "the run ended before the signal could be sent"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=TIMEOUT_S)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    _assert_interrupted_folder(out, 30001)


@pytest.mark.slow
def test_sigterm_while_the_model_is_built_still_writes_the_summary(tmp_path):
    """SIGTERM before the first step (here: as soon as the process has started the command):
    the run stops at t = 0 with its summary, exit 130."""
    child = textwrap.dedent(r"""
        import os, signal, sys
        from gaussopt.simulation import run
        real = run.make_simulator
        def make_simulator(*a, **k):
            os.kill(os.getpid(), signal.SIGTERM)
            return real(*a, **k)
        run.make_simulator = make_simulator
        from gaussopt.cli import main
        sys.exit(main(sys.argv[1:]))
    """)
    out = tmp_path / "o"
    proc = subprocess.run([sys.executable, "-c", child, "simulate", "seed_turn", "--out", str(out)],
                          env=subprocess_env(), capture_output=True, text=True, timeout=TIMEOUT_S)
    assert proc.returncode == 130, proc.stderr
    s = _assert_interrupted_folder(out)
    assert s["rows"] == 1 and s["t_end"] == 0.0


# ---- a bad --out, found before the work ---------------------------------------------------------


@pytest.fixture
def no_work(monkeypatch):
    """Fails the test if a simulator is built."""
    from gaussopt.simulation import run as run_mod

    def never(*a, **k):
        raise AssertionError("the work started")

    monkeypatch.setattr(run_mod, "make_simulator", never)


@pytest.mark.slow
def test_bad_out_is_one_line_and_exit_2_before_the_work(tmp_path, capsys, no_work):
    afile = tmp_path / "file.txt"
    afile.write_text("x")
    cases = {
        str(afile): "existing file",
        str(afile / "sub"): "existing file",
        "/proc/gaussopt-cannot-be-here": "cannot write",
    }
    for out, fragment in cases.items():
        assert main(["simulate", "seed_turn", "--out", out]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and out in err[0] and fragment in err[0], err
        assert "Traceback" not in err[0]
    assert afile.read_text() == "x"


def _unshare_works() -> bool:
    if not shutil.which("unshare") or sys.platform != "linux":
        return False
    probe = subprocess.run(["unshare", "-rm", "sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt"],
                           capture_output=True, timeout=30)
    return probe.returncode == 0


UNSHARE = _unshare_works()
needs_tmpfs = pytest.mark.skipif(not UNSHARE, reason="cannot mount a tmpfs here (unshare -rm: no user namespaces)")


def _in_tmpfs(mount: Path, size_kb: int, argv: list[str], options: str = "") -> subprocess.CompletedProcess:
    """Run ``argv`` in a mount namespace of its own, with a tmpfs of ``size_kb`` at ``mount``."""
    mount.mkdir(parents=True, exist_ok=True)
    quoted = " ".join("'" + a.replace("'", "'\\''") + "'" for a in argv)
    script = f"mount -t tmpfs -o size={size_kb}k{options} tmpfs '{mount}' && {quoted}; rc=$?; " \
             f"echo '---'; ls -A '{mount}' '{mount}'/* 2>/dev/null; " \
             f"cat '{mount}/o/summary.json' 2>/dev/null; exit $rc"
    return subprocess.run(["unshare", "-rm", "sh", "-c", script], env=subprocess_env(), capture_output=True,
                          text=True, timeout=TIMEOUT_S)


@pytest.mark.slow
@needs_tmpfs
def test_read_only_file_system_is_one_line_and_exit_2(tmp_path):
    proc = _in_tmpfs(tmp_path / "ro", 1024, [sys.executable, "-m", "gaussopt", "simulate", "seed_turn",
                                             "--out", str(tmp_path / "ro" / "o")], options=",ro")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    err = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(err) == 1 and "Read-only file system" in err[0] and str(tmp_path / "ro" / "o") in err[0], err


# ---- a full disk ------------------------------------------------------------------------------


class DiskBudget:
    """A disk that takes ``budget`` bytes of table data, then fails with ENOSPC: the block
    that crosses the budget is written (a real disk writes what fits) and its write fails.
    The CSV rows go from pyarrow's writer straight to the file, so the budget is counted
    on the stream's own count of the bytes in its file. A CSV stream writes a block
    either whole (``_write_block``) or as the text that the shared formatting threads
    made of it (``_write_text``): both are wrapped."""

    def __init__(self, budget: int):
        self.budget = budget
        self.used = 0
        self.failed = False

    def wrap(self, real):
        def write_block(stream, *block):
            before = stream.bytes_written
            real(stream, *block)
            self.used += stream.bytes_written - before
            if self.used > self.budget:
                self.failed = True
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        return write_block


@pytest.mark.slow
@pytest.mark.parametrize("budget", [10, 200_000, 1_000_000, 3_000_000])
def test_full_disk_while_the_tables_are_written(tmp_path, monkeypatch, capsys, budget):
    """The writer fails with ENOSPC after ``budget`` bytes (in the trajectory, then in the
    reactions): one line naming the file and the free space, exit 3, no temporary file,
    the half-written tables removed, and summary.json saying the run failed."""
    disk = DiskBudget(budget)
    monkeypatch.setattr(tables.CsvStream, "_write_block", disk.wrap(tables.CsvStream._write_block))
    monkeypatch.setattr(tables.CsvStream, "_write_text", disk.wrap(tables.CsvStream._write_text))
    out = tmp_path / "o"
    code = main(["simulate", "seed_turn", "--out", str(out), "--quiet"])
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert disk.failed and code == 3
    assert len(err) == 1 and "Traceback" not in err[0], err
    assert "No space left on device" in err[0] and " free there" in err[0]
    assert (f"{out / 'trajectory.csv'}: cannot write it" in err[0]) or (f"{out / 'reactions.csv'}: cannot write it" in err[0])
    assert _hidden(out) == []
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]
    s = _summary(out)
    assert s["complete"] is False and s["status"] == "failed" and "No space left on device" in s["message"]


@pytest.mark.slow
def test_full_disk_when_a_table_is_made_durable(tmp_path, monkeypatch, capsys):
    """ENOSPC from fsync in the tables' close (where the old streams failed outside the
    run's error handling and left a hidden half-written table)."""
    real = os.fsync
    hit = []

    def fsync(fd):
        st = os.fstat(fd)
        for p in tmp_path.glob(".o.partial-*/.reactions.csv.*"):  # the folder being written
            if p.stat().st_ino == st.st_ino:
                hit.append(p)
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd)

    monkeypatch.setattr(tables.os, "fsync", fsync)
    out = tmp_path / "o"
    code = main(["simulate", "seed_turn", "--out", str(out), "--quiet"])
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert hit and code == 3 and len(err) == 1, err
    assert f"{out / 'reactions.csv'}: cannot write it (No space left on device)" in err[0]
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]
    assert _summary(out)["status"] == "failed"


def test_full_disk_in_parquet(tmp_path, monkeypatch, capsys):
    real = tables.ParquetStream._write_block
    count = []

    def write_block(self, table):
        count.append(1)
        if len(count) == 2:  # the reactions table (seed_turn: one block each)
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, table)

    monkeypatch.setattr(tables.ParquetStream, "_write_block", write_block)
    out = tmp_path / "o"
    assert main(["simulate", "seed_turn", "--out", str(out), "--quiet", "--format", "parquet",
                 "--no-plots", "--every", "1"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ".parquet: cannot write it (No space left on device)" in err[0], err
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]


@pytest.mark.slow
def test_full_disk_for_the_figures_keeps_the_tables(tmp_path, monkeypatch, capsys):
    from gaussopt.output.figures import run as plotting

    real = plotting.save_figure
    n = []

    def save_figure(fig, path, **kw):  # (in the figure process too: it is forked from here)
        n.append(path)
        if Path(path).name == "speeds.png":
            raise atomic.OutputError(f"{path}: cannot write it (No space left on device)")
        return real(fig, path, **kw)

    monkeypatch.setattr(plotting, "save_figure", save_figure)
    out = tmp_path / "o"
    assert main(["simulate", "seed_turn", "--out", str(out), "--quiet"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "speeds.png: cannot write it" in err[0] and "the tables are complete" in err[0]
    s = _summary(out)
    assert s["complete"] is False and s["status"] == "failed"
    assert len(read_table(out, "trajectory")["t"]) == 5001 and _hidden(out) == []


FILL_CHILD = textwrap.dedent(r"""
    import json, os, sys
    from pathlib import Path
    from gaussopt.problem import load_problem, resolve_problem
    from gaussopt.simulation.run import run_problem
    o = run_problem(load_problem(resolve_problem("seed_turn")), Path(sys.argv[1]), plots=True)
    print(json.dumps({"status": o.summary["status"], "message": o.summary["message"]}))
""")


@pytest.mark.slow
@needs_tmpfs
@pytest.mark.parametrize("size_kb", [8, 512, 2048, 4400, 4800, 16384])
def test_full_tmpfs(tmp_path, size_kb):
    """A real small tmpfs, the run started past the size check (through the library): at
    every size the folder has its summary and no temporary file; a run that could not
    write everything says failed, names the file and the free space, and keeps no half
    table; one that could is complete."""
    mount = tmp_path / "m"
    proc = _in_tmpfs(mount, size_kb, [sys.executable, "-c", FILL_CHILD, str(mount / "o")])
    assert proc.returncode == 0, proc.stderr[-2000:]
    head, _, listing = proc.stdout.partition("---\n")
    result = json.loads(head.strip().splitlines()[-1])
    names = listing.split()
    assert "summary.json" in names and not [n for n in names if n.startswith(".")], listing
    if result["status"] == "completed":
        assert {"trajectory.csv", "reactions.csv", "path.png", "speeds.png", "electrical.png"} <= set(names)
    else:
        assert result["status"] == "failed" and "No space left on device" in result["message"]
        assert " free there" in result["message"]
    if size_kb >= 16384:
        assert result["status"] == "completed"
    if size_kb <= 512:
        assert result["status"] == "failed" and "trajectory.csv" not in names


@pytest.mark.slow
@needs_tmpfs
def test_a_run_that_does_not_fit_a_real_tmpfs_is_refused(tmp_path):
    mount = tmp_path / "m"
    proc = _in_tmpfs(mount, 2048, [sys.executable, "-m", "gaussopt", "simulate", "seed_turn", "--out",
                                   str(mount / "o")])
    assert proc.returncode == 2, proc.stderr
    err = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(err) == 1 and "are free there" in err[0] and "--every" in err[0], err


def test_a_folder_where_not_even_the_summary_fits(tmp_path, monkeypatch, capsys):
    """The first summary.json cannot be written (the disk is full from the start): one line,
    exit 3, no table file made."""
    from gaussopt.simulation import result as result_mod

    def write_json(path, obj):
        raise atomic.OutputError(f"{path}: cannot write it (No space left on device)")

    monkeypatch.setattr(result_mod, "write_json", write_json)
    out = tmp_path / "o"
    assert main(["simulate", "seed_turn", "--out", str(out), "--quiet"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "summary.json: cannot write it" in err[0] and "the run did not start" in err[0], err
    assert list(out.iterdir()) == []
