"""The figures drawn by forked processes (gaussopt.output.figure_process) against the same
figures drawn in the process (figures.run.plot_run): the same files byte for byte; a file that
cannot be written is the same OSError; a child that dies costs the figures nothing (the
caller draws them); the children are reaped and ignore Ctrl-C.

Each check runs in a fresh interpreter: a fork is only made from a process with one thread,
which pytest's process need not be.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from gaussopt.cli import main
from gaussopt.output.figures.run import plot_run

from helpers import subprocess_env

pytestmark = pytest.mark.slow  # each check in a fresh interpreter


def _python(code: str, tmp_path: Path) -> dict:
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=tmp_path,
                          env=subprocess_env(MPLBACKEND="Agg"), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _columns(tmp_path: Path, slip: bool = True) -> Path:
    """Columns of a made-up run with every figure (road and slip too), saved as .npz."""
    t = np.linspace(0.0, 4.0, 4001)
    cols = {"t": t, "x": np.cos(t), "y": np.sin(2 * t), "psi": t, "V": 0.3 + 0.1 * np.sin(3 * t),
            "Omega": np.cos(t), "phi1": t, "phi2": 2 * t, "i1": np.sin(5 * t), "i2": np.cos(5 * t),
            "U1": np.where(t < 2, 12.0, 6.0), "U2": np.full_like(t, 12.0), "s": 0.3 * t,
            "h": 0.01 * np.sin(9 * t), "z": 0.01 * np.sin(9 * t - 0.3)}
    if slip:
        cols.update(v_slip_lat=np.where(t > 3, 0.01, 0.0), v_slip1=0.002 * np.sin(t), v_slip2=0.0 * t)
    path = tmp_path / "cols.npz"
    np.savez(path, **cols)
    return path


PRELUDE = """
    import json, os, signal, sys, time
    import numpy as np
    from pathlib import Path
    from gaussopt.output.figure_process import FigureProcess
    cols = dict(np.load(sys.argv[1] if len(sys.argv) > 1 else "cols.npz"))
"""


def test_forked_figures_are_the_in_process_figures_byte_for_byte(tmp_path):
    cols_path = _columns(tmp_path)
    expected = plot_run(dict(np.load(cols_path)), tmp_path / "here")
    got = _python(PRELUDE + """
    fp = FigureProcess.start()
    assert fp is not None, "no fork in a fresh interpreter"
    time.sleep(0.5)  # let it import matplotlib
    paths = fp.draw("run", columns=cols, outdir="there")
    print(json.dumps({"paths": [str(p) for p in paths]}))
    """, tmp_path)
    assert [Path(p).name for p in got["paths"]] == [p.name for p in expected]
    assert len(expected) == 5  # path, speeds, electrical, road, slip: the child and its helper drew
    for p in expected:
        assert (tmp_path / "there" / p.name).read_bytes() == p.read_bytes(), p.name
    assert not list((tmp_path / "there").glob(".*"))  # no temporary files left


def test_a_file_that_cannot_be_written_is_the_childs_oserror(tmp_path, monkeypatch):
    _columns(tmp_path, slip=False)
    (tmp_path / "blocked").write_text("a file where the folder should be")
    got = _python(PRELUDE + """
    fp = FigureProcess.start()
    try:
        fp.draw("run", columns=cols, outdir="blocked")
    except OSError as err:
        print(json.dumps({"type": type(err).__name__, "message": str(err)}))
    else:
        print(json.dumps({"type": None}))
    """, tmp_path)
    monkeypatch.chdir(tmp_path)  # the same relative file names in the messages
    with pytest.raises(OSError) as here:
        plot_run(dict(np.load("cols.npz")), "blocked")
    # the same error, named after whichever figure its process tried first
    form = re.compile(r"blocked/(path|speeds|electrical|road)\.png: cannot write it \(File exists\)")
    assert got["type"] == type(here.value).__name__
    assert form.fullmatch(got["message"]) and form.fullmatch(str(here.value)), (got, str(here.value))


def test_a_dead_child_means_drawing_here_and_every_child_is_reaped(tmp_path):
    _columns(tmp_path, slip=False)
    got = _python(PRELUDE + """
    import multiprocessing
    fp = FigureProcess.start()
    pid = fp._process.pid
    os.kill(pid, signal.SIGINT)  # ignored: Ctrl-C is the run's business
    time.sleep(0.3)
    alive_after_sigint = fp._process.is_alive()
    os.kill(pid, signal.SIGKILL)
    drawn = fp.draw("run", columns=cols, outdir="out")
    print(json.dumps({"sigint_ignored": alive_after_sigint, "drawn": drawn,
                      "children": len(multiprocessing.active_children())}))
    """, tmp_path)
    assert got == {"sigint_ignored": True, "drawn": None, "children": 0}


def test_simulate_draws_its_figures_forked_and_leaves_no_child(tmp_path):
    got = _python("""
    import json, multiprocessing
    from gaussopt.cli import main
    code = main(["simulate", "seed_turn", "--out", "run", "--quiet"])
    print(json.dumps({"code": code, "children": len(multiprocessing.active_children()),
                      "files": sorted(p for p in __import__("os").listdir("run"))}))
    """, tmp_path)
    assert got["code"] == 0 and got["children"] == 0
    assert {"path.png", "speeds.png", "electrical.png", "summary.json"} <= set(got["files"])
    # the same figures as a run drawn in this (pytest's) process, where they may be drawn here
    assert main(["simulate", "seed_turn", "--out", str(tmp_path / "here"), "--quiet"]) == 0
    for name in ("path.png", "speeds.png", "electrical.png"):
        assert (tmp_path / "run" / name).read_bytes() == (tmp_path / "here" / name).read_bytes(), name


def test_figures_handed_over_before_a_table_fails_are_removed(tmp_path):
    """The figures are handed to the figure process with the last row, before the tables
    are closed; when closing a table then fails (ENOSPC from fsync), the run failed: the
    figures drawn meanwhile are waited for and removed, as the tables are, and no child is
    left."""
    got = _python("""
    import errno, json, multiprocessing, os
    from pathlib import Path
    from gaussopt.cli import main
    from gaussopt.output import tables
    real, hit = os.fsync, []

    def fsync(fd):
        st = os.fstat(fd)
        for p in Path(".").glob(".run.partial-*/.reactions.csv.*"):  # the folder being written
            if p.stat().st_ino == st.st_ino:
                hit.append(str(p))
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd)

    tables.os.fsync = fsync
    code = main(["simulate", "seed_turn", "--out", "run", "--quiet"])
    print(json.dumps({"code": code, "hit": bool(hit), "children": len(multiprocessing.active_children()),
                      "files": sorted(os.listdir("run"))}))
    """, tmp_path)
    assert got == {"code": 3, "hit": True, "children": 0, "files": ["summary.json"]}


def test_an_ensemble_draws_its_figures_forked_the_same_as_here(tmp_path):
    """``simulate --runs``: the three ensemble figures drawn at once by the figure process
    and its helpers are the files drawn in this process, byte for byte; no child is left."""
    args = ["--runs", "4", "--workers", "1", "--seed", "3", "--quiet"]
    got = _python(f"""
    import json, multiprocessing, os
    from gaussopt.cli import main
    code = main(["simulate", "rough_road", "--out", "ens", *{args!r}])
    print(json.dumps({{"code": code, "children": len(multiprocessing.active_children()),
                      "files": sorted(os.listdir("ens"))}}))
    """, tmp_path)
    assert got["code"] == 0 and got["children"] == 0
    from gaussopt.simulation import ensemble as ens

    here = tmp_path / "here"
    from gaussopt.problem import resolve_problem

    result = ens.run_ensemble(resolve_problem("rough_road"), 4, seed=3, workers=1)
    here.mkdir()
    drawn = result.plot(here)
    names = ("ensemble_bands.png", "ensemble_loads.png", "ensemble_peaks.png")
    assert [p.name for p in drawn] == list(names) and set(names) <= set(got["files"])
    for name in names:
        assert (tmp_path / "ens" / name).read_bytes() == (here / name).read_bytes(), name


def test_optimize_draws_its_figures_forked_the_same_as_here(tmp_path):
    got = _python("""
    import json, multiprocessing, os
    from gaussopt.cli import main
    code = main(["optimize", "figure_eight", "--out", "opt", "--quiet"])
    print(json.dumps({"code": code, "children": len(multiprocessing.active_children()),
                      "files": sorted(os.listdir("opt"))}))
    """, tmp_path)
    assert got["code"] == 0 and got["children"] == 0
    assert main(["optimize", "figure_eight", "--out", str(tmp_path / "here"), "--quiet"]) == 0
    names = ("path.png", "voltages.png", "currents.png")
    assert set(names) <= set(got["files"])
    for name in names:
        assert (tmp_path / "opt" / name).read_bytes() == (tmp_path / "here" / name).read_bytes(), name


@pytest.mark.parametrize("limited", [False, True])
def test_start_refuses_where_a_fork_is_not_safe(limited, tmp_path):
    """Another thread running, or an address space limited below what threads need: None."""
    got = _python("""
    import json, resource, threading, time
    from gaussopt.output import tables
    from gaussopt.output.figure_process import FigureProcess
    if %s:
        resource.setrlimit(resource.RLIMIT_AS, (tables.ADDRESS_SPACE_FOR_THREADS - 1, resource.RLIM_INFINITY))
        started = FigureProcess.start()
    else:
        t = threading.Thread(target=time.sleep, args=(2,)); t.start()
        started = FigureProcess.start()
    print(json.dumps({"started": started is not None}))
    """ % limited, tmp_path)
    assert got == {"started": False}
