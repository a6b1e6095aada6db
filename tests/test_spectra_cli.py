"""``gaussopt spectra`` writes its files as one transaction: into the folder that holds the
reactions, the set of one invocation is put in place together (a re-run moves the earlier
set whole into ``spectra.previous-<stamp>/``, the run's other files untouched); into a
``--out`` of its own, as a result folder (an earlier result there is moved aside whole). A
signal or a failure before the set is in place leaves every folder as it was; one after
is ignored."""

from __future__ import annotations

import errno
import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from gaussopt.cli import main
from gaussopt.output.figures import spectra as spectra_figures

NEW_SET = {"spectra.csv", "range_mean.csv", "psd.csv", "spectra.json", "spectra_exceedance.png", "spectra_psd.png"}
"""The files of a set of N1, N2 with no road."""


def _tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (relative name -> bytes), hidden ones included."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def reactions(tmp_path) -> Path:
    """A folder with nothing but a reactions.csv of two sines (no road, no summary.json)."""
    from gaussopt.output.tables import write_csv

    folder = tmp_path / "log"
    folder.mkdir()
    t = np.arange(3000) * 1e-3
    write_csv(folder / "reactions.csv", {"t": t, "N1": 300 + 20 * np.sin(7 * t), "N2": 300 + 5 * np.sin(31 * t)})
    return folder


def _earlier_set(folder: Path) -> dict[str, bytes]:
    """Run the command once and add a file of the set a road run has (road_psd.png), as an
    earlier invocation on other settings could leave; the folder's files."""
    assert main(["spectra", str(folder), "--reactions", "N1", "--quiet"]) == 0
    (folder / "road_psd.png").write_bytes(b"an earlier set's figure")
    return _tree(folder)


def test_a_rerun_replaces_the_earlier_set_whole_and_keeps_it(reactions, capsys):
    before = _earlier_set(reactions)
    capsys.readouterr()
    assert main(["spectra", str(reactions), "--reactions", "N1,N2", "--quiet"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    kept = [p for p in reactions.iterdir() if p.name.startswith("spectra.previous-")]
    assert len(kept) == 1 and kept[0].is_dir()
    assert len(err) == 1 and str(kept[0]) in err[0] and err[0].startswith("gaussopt: note:"), err
    # the earlier set, whole and byte-identical, aside; nothing of it mixed with the new one
    assert _tree(kept[0]) == {k: v for k, v in before.items() if k != "reactions.csv"}
    assert {p.name for p in reactions.iterdir() if p.is_file()} == NEW_SET | {"reactions.csv"}
    assert (reactions / "reactions.csv").read_bytes() == before["reactions.csv"]
    doc = json.loads((reactions / "spectra.json").read_text())["spectra"]
    assert set(doc["del"]) == {"N1", "N2"}
    assert not [p for p in reactions.iterdir() if p.name.startswith(".")]


def test_the_runs_own_files_are_kept(tmp_path):
    """Into a simulate folder: its files stay byte-identical; the set joins them."""
    import yaml

    from gaussopt.problem import resolve_problem

    tree = yaml.safe_load(Path(resolve_problem("seed_turn")).read_text())
    tree["simulation"] = {"duration": 0.5, "dt": 0.001}
    problem = tmp_path / "short.yaml"
    problem.write_text(yaml.safe_dump(tree))
    run = tmp_path / "run"
    assert main(["simulate", str(problem), "--out", str(run), "--no-plots", "--quiet"]) == 0
    before = _tree(run)
    for _ in range(2):
        assert main(["spectra", str(run), "--reactions", "N1,N2", "--quiet"]) == 0
    after = _tree(run)
    assert all(after[name] == data for name, data in before.items())
    assert {p.name for p in run.iterdir() if p.is_file()} == set(before) | NEW_SET


def _interrupt_after_tables(monkeypatch, exc):
    """Make the figures (written after every table) raise ``exc``."""
    def broken(*args, **kwargs):
        raise exc

    monkeypatch.setattr(spectra_figures, "write_spectra_figures", broken)


def test_a_signal_while_writing_leaves_the_folder_as_it_was(reactions, monkeypatch, capsys):
    before = _earlier_set(reactions)
    _interrupt_after_tables(monkeypatch, KeyboardInterrupt())
    assert main(["spectra", str(reactions), "--reactions", "N1,N2", "--quiet"]) == 130
    assert _tree(reactions) == before
    assert capsys.readouterr().err.strip().splitlines() == ["gaussopt: interrupted"]


def test_a_full_disk_while_writing_exits_3_and_leaves_the_folder_as_it_was(reactions, monkeypatch, capsys):
    from gaussopt.output.atomic import write_error

    before = _earlier_set(reactions)
    capsys.readouterr()

    def full(*args, **kwargs):
        raise write_error(Path(args[0]) / "spectra_psd.png", OSError(errno.ENOSPC, "No space left on device"))

    monkeypatch.setattr(spectra_figures, "write_spectra_figures", full)
    assert main(["spectra", str(reactions), "--reactions", "N1,N2", "--quiet"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device" in err[0] and "nothing was put in place" in err[0], err
    assert str(reactions / "spectra_psd.png") in err[0] and ".partial" not in err[0], err
    assert _tree(reactions) == before


def test_a_signal_while_the_set_is_put_in_place_is_ignored(reactions, monkeypatch):
    """A SIGINT that lands between the renames is held back until every file is in place,
    and then ignored: the set is whole, exit 0."""
    from gaussopt.output import transaction

    _earlier_set(reactions)
    real, sent = os.rename, []

    def rename(src, dst):
        if not sent and Path(dst).parent == reactions and Path(dst).name in NEW_SET:
            sent.append(1)
            os.kill(os.getpid(), signal.SIGINT)
        return real(src, dst)

    monkeypatch.setattr(transaction.os, "rename", rename)
    assert main(["spectra", str(reactions), "--reactions", "N1,N2", "--quiet"]) == 0
    assert sent
    assert {p.name for p in reactions.iterdir() if p.is_file()} == NEW_SET | {"reactions.csv"}


def test_a_failed_rename_puts_the_folder_back(reactions, monkeypatch, capsys):
    from gaussopt.output import transaction

    before = _earlier_set(reactions)
    capsys.readouterr()
    real, calls = os.rename, []

    def rename(src, dst):
        calls.append(dst)
        if Path(dst).name == "spectra.json" and Path(src).parent.name.startswith(".spectra.partial-"):
            raise OSError(errno.EIO, "Input/output error")
        return real(src, dst)

    monkeypatch.setattr(transaction.os, "rename", rename)
    assert main(["spectra", str(reactions), "--reactions", "N1,N2", "--quiet"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Input/output error" in err[0], err
    assert _tree(reactions) == before


# ---- --out: a result folder of its own -----------------------------------------------------


def test_out_moves_an_earlier_result_aside_whole(reactions, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["spectra", str(reactions), "--reactions", "N1", "--out", str(out), "--quiet"]) == 0
    (out / "notes.txt").write_text("the user's own\n")
    before = _tree(out)
    capsys.readouterr()
    assert main(["spectra", str(reactions), "--reactions", "N1,N2", "--out", str(out), "--quiet"]) == 0
    aside = [p for p in tmp_path.iterdir() if p.name.startswith("out.previous-")]
    assert len(aside) == 1 and _tree(aside[0]) == before
    assert {p.name for p in out.iterdir()} == NEW_SET
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(aside[0]) in err[0], err


@pytest.mark.parametrize("existing", [False, True])
def test_out_interrupted_leaves_nothing(reactions, tmp_path, monkeypatch, existing):
    out = tmp_path / "deep" / "out"
    if existing:
        assert main(["spectra", str(reactions), "--reactions", "N1", "--out", str(out), "--quiet"]) == 0
    before = _tree(tmp_path)
    _interrupt_after_tables(monkeypatch, KeyboardInterrupt())
    assert main(["spectra", str(reactions), "--reactions", "N1,N2", "--out", str(out), "--quiet"]) == 130
    assert _tree(tmp_path) == before
    assert (tmp_path / "deep").exists() == existing  # the folders made for it go again
    assert not [p for p in (tmp_path / "deep").glob("*")] or existing


def test_out_where_a_file_is_in_the_way_is_one_line_and_2(reactions, tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    assert main(["spectra", str(reactions), "--reactions", "N1", "--out", str(tmp_path / "file" / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gaussopt: --out ") and "existing file" in err[0], err


def test_out_that_holds_the_folder_read_is_refused(reactions, capsys):
    before = _tree(reactions.parent)
    assert main(["spectra", str(reactions), "--reactions", "N1", "--out", str(reactions.parent)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the folder being read" in err[0], err
    assert _tree(reactions.parent) == before


def test_out_naming_the_folder_itself_writes_into_it(reactions):
    assert main(["spectra", str(reactions), "--reactions", "N1", "--out", str(reactions / "."), "--quiet"]) == 0
    assert (reactions / "spectra.json").is_file() and (reactions / "reactions.csv").is_file()
