"""An ensemble writes each finished run to ``runs.journal.csv`` as it arrives, so that a
parent killed half way (SIGKILL: no handler runs) keeps them, with the numbers of a run that
was not killed; a finished ensemble leaves no journal."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest
import yaml

from gaussopt.cli import main
from gaussopt.problem import resolve_problem
from gaussopt.simulation.ensemble import run_ensemble
from gaussopt.simulation.ensemble_journal import JOURNAL_NAME, RunJournal

from helpers import subprocess_env

SEED = 7


@pytest.fixture(scope="module")
def short_road(tmp_path_factory):
    data = yaml.safe_load(resolve_problem("rough_road").read_text())
    data["name"] = "rough_journal"
    data["simulation"]["duration"] = 0.5
    data["disturbances"]["road"].update(length=2.0, start=0.05, spacing={"mean": 0.2, "std": 0.05})
    path = tmp_path_factory.mktemp("journal") / "rough_journal.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _rows(path):
    """The rows of a runs table by run index, without the wall time."""
    lines = path.read_text().splitlines()
    assert lines[0].endswith(",wall_time_s")
    return lines[0], {int(r.split(",", 1)[0]): r.rsplit(",", 1)[0] for r in lines[1:]}


def test_the_journal_holds_each_run_as_it_arrives(short_road, tmp_path):
    journal = RunJournal(tmp_path)
    seen = []

    def on_run(outcome):
        journal.add(outcome)
        seen.append(outcome.index)
        header, rows = _rows(tmp_path / JOURNAL_NAME)  # on disk already, before the next run
        assert sorted(rows) == sorted(seen)

    ens = run_ensemble(short_road, 4, seed=SEED, workers=1, on_run=on_run)
    journal.close(remove=False)
    assert seen == [0, 1, 2, 3] and ens.complete
    header, rows = _rows(tmp_path / JOURNAL_NAME)
    out = tmp_path / "out"
    assert main(["simulate", str(short_road), "--runs", "4", "--seed", str(SEED), "--workers", "1",
                 "--out", str(out), "--quiet", "--no-plots"]) == 0
    assert not (out / JOURNAL_NAME).exists()
    ref_header, ref = _rows(out / "runs.csv")
    assert header == ref_header and rows == ref


@pytest.mark.slow
def test_a_killed_parent_keeps_the_finished_runs(short_road, tmp_path):
    out = tmp_path / "killed"
    runs = 400
    proc = subprocess.Popen(
        [sys.executable, "-m", "gaussopt", "simulate", str(short_road), "--runs", str(runs), "--seed", str(SEED),
         "--workers", "1", "--out", str(out), "--no-plots"],
        env=subprocess_env(GAUSSOPT_PROGRESS_INTERVAL="0.2"), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    lines = []
    while True:
        line = proc.stderr.readline()
        assert line, lines
        lines.append(line)
        if f"/{runs} runs (" in line and int(line.split("/")[0]) >= 3:
            break
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    assert not (out / "runs.csv").exists() and not (out / "ensemble.json").exists()
    done = int(lines[-1].split("/")[0])
    (writing,) = tmp_path.glob(".killed.partial-*")  # the folder the ensemble was written in
    header, rows = _rows(writing / JOURNAL_NAME)
    assert len(rows) >= done and len(rows) < runs
    ref_out = tmp_path / "ref"
    assert main(["simulate", str(short_road), "--runs", str(len(rows)), "--seed", str(SEED), "--workers", "1",
                 "--out", str(ref_out), "--quiet", "--no-plots"]) == 0
    ref_header, ref = _rows(ref_out / "runs.csv")
    assert header == ref_header and rows == ref
