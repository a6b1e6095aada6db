"""Commands without a ``spectra`` section do not import the load-spectra stage.

``gaussopt.fatigue`` imports ``scipy.signal``, about a second of CPU time: a command whose
problem has no ``spectra`` section must not pay for it. Each command runs in a child
interpreter (a fresh ``sys.modules``) through the package's ``__main__``; the child then
reports which of the watched modules it imported. The reference: the same command on a
problem with a ``spectra`` section does import them (so the check can fail).

An ensemble's worker with a ``spectra`` section counts cycles (``counting``, ``loads``): it
does not load the pooling (``pool``, ``student``) nor the PSDs (``psd``). The references:
the parent's pooling and a run's spectra with PSDs do load them.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from helpers import run_cli, subprocess_env

from gaussopt.problem import resolve_problem

WATCHED = ("gaussopt.fatigue", "scipy.signal")
TIMEOUT_S = 300


def short_identify(tmp_path: Path, spectra: bool) -> Path:
    """identify_demo on the first 2 s of its log, one parameter, the initial state given (a
    solve of a fraction of a second); with ``spectra``, a spectra section."""
    demo = resolve_problem("identify_demo")
    lines = (demo.parent / "identify_demo.csv").read_text(encoding="utf-8").splitlines()
    (tmp_path / "short.csv").write_text("\n".join(lines[:202]) + "\n", encoding="utf-8")
    data = yaml.safe_load(demo.read_text(encoding="utf-8"))
    data["simulation"]["duration"] = 2.0
    data["voltages"] = [v for v in data["voltages"] if v["t"] < 2.0]
    data["identify"].update(log="short.csv", parameters=["robot.resistance.linear"], initial_state="given",
                            starts=1)
    data["identify"].pop("bounds", None)
    if spectra:
        data["spectra"] = {}
    path = tmp_path / ("with_spectra.yaml" if spectra else "short.yaml")
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


@pytest.mark.parametrize("spectra", [False, True])
def test_identify_imports_the_spectra_stage_only_with_a_spectra_section(tmp_path, spectra):
    problem = short_identify(tmp_path, spectra)
    got = run_cli(WATCHED, "identify", str(problem), "--no-plots", "--quiet", "--out", str(tmp_path / "out"))
    assert got["code"] == 0
    assert sorted(got["imported"]) == (sorted(WATCHED) if spectra else [])


def test_an_ensemble_without_spectra_does_not_import_the_spectra_stage(tmp_path):
    data = yaml.safe_load(resolve_problem("seed_turn").read_text(encoding="utf-8"))
    data["simulation"]["duration"] = 0.5
    problem = tmp_path / "short.yaml"
    problem.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    got = run_cli(WATCHED, "simulate", str(problem), "--runs", "2", "--workers", "1", "--no-plots", "--quiet",
                  "--out", str(tmp_path / "out"))
    assert got["code"] == 0
    assert got["imported"] == []


PARTS = ("gaussopt.fatigue.pool", "gaussopt.fatigue.psd", "gaussopt.fatigue.student")

WORKER = """
import json, sys
import numpy as np
import gaussopt.simulation.jobs  # the worker's entry
at_import = sorted(m for m in sys.modules if m.startswith("gaussopt.fatigue"))
from gaussopt.fatigue import LoadSpectra, SpectraError, rounding_gates
from gaussopt.problem.specs import SpectraSpec
mode = sys.argv[1]
spec = SpectraSpec(reactions=("N1",))
acc = LoadSpectra(spec, ("N1",), psd=mode == "psd", gates=rounding_gates(600.0, ("N1",)))
acc.feed({"t": np.arange(500) * 1e-3, "N1": np.sin(np.arange(500) / 7.0)})
counts = acc.finish().counts()  # what a worker sends
if mode == "pool":  # the parent's part
    from gaussopt.fatigue import PooledSpectra, run_columns
    pool = PooledSpectra(); pool.add(counts); pool.add(counts); pool.result(); pool.distribution()
    run_columns(counts)
print(json.dumps({"at_import": at_import, "imported": [m for m in %r if m in sys.modules]}))
""" % (PARTS,)


@pytest.mark.parametrize("mode, want", [("worker", []), ("psd", ["gaussopt.fatigue.psd"]),
                                        ("pool", ["gaussopt.fatigue.pool", "gaussopt.fatigue.student"])])
def test_a_worker_counts_cycles_without_the_pooling_and_the_psds(mode, want):
    proc = subprocess.run([sys.executable, "-c", WORKER, mode], capture_output=True, text=True,
                          env=subprocess_env(), timeout=TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["at_import"] == []
    assert got["imported"] == want
