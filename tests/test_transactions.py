"""Result folders are transactions: a re-run never destroys the result it replaces, never
deletes a file gaussopt did not write, and never leaves an earlier result's files mixed in
with the new one (:mod:`gaussopt.output.transaction` and the commands that use it)."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest
import yaml

from gaussopt.cli import main
from gaussopt.output.atomic import OutputError
from gaussopt.output.transaction import ResultFolder


def _short_problem(tmp_path: Path, duration: float = 0.2) -> Path:
    from gaussopt.problem import resolve_problem

    tree = yaml.safe_load(Path(resolve_problem("seed_turn")).read_text())
    tree["simulation"] = {"duration": duration, "dt": 0.001}
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(tree))
    return path


def _siblings(target: Path, label: str) -> list[Path]:
    return sorted(p for p in target.parent.iterdir() if p.name.startswith(f"{target.name}.{label}-"))


def test_a_new_folder_becomes_the_target(tmp_path):
    target = tmp_path / "run"
    with ResultFolder(target) as folder:
        assert folder.path != target and folder.path.parent == tmp_path and folder.path.name.startswith(".")
        (folder.path / "a.txt").write_text("new")
        assert folder.settle(True) == target
    assert (target / "a.txt").read_text() == "new" and folder.note is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_complete_result_moves_the_earlier_one_aside_whole(tmp_path):
    target = tmp_path / "run"
    target.mkdir()
    (target / "old.png").write_text("old figure")
    (target / "mine.parquet").write_text("the user's own")
    with ResultFolder(target) as folder:
        (folder.path / "a.txt").write_text("new")
        folder.settle(True)
    assert sorted(p.name for p in target.iterdir()) == ["a.txt"]  # nothing of the earlier result mixed in
    (aside,) = _siblings(target, "previous")
    assert (aside / "mine.parquet").read_text() == "the user's own"
    assert (aside / "old.png").read_text() == "old figure"
    assert str(aside) in folder.note


@pytest.mark.parametrize("how", ["incomplete", "exception"])
def test_an_incomplete_result_leaves_the_earlier_one_as_it_was(tmp_path, how):
    target = tmp_path / "run"
    target.mkdir()
    (target / "trajectory.csv").write_text("complete earlier rows")
    folder = ResultFolder(target)
    with pytest.raises(RuntimeError) if how == "exception" else _nothing():
        with folder:
            (folder.path / "trajectory.csv").write_text("partial")
            if how == "exception":
                raise RuntimeError("a failure during the work")
            folder.settle(False)
    assert (target / "trajectory.csv").read_text() == "complete earlier rows"
    (partial,) = _siblings(target, "incomplete")
    assert (partial / "trajectory.csv").read_text() == "partial" and folder.final == partial
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_nothing_written_leaves_nothing(tmp_path):
    target = tmp_path / "run"
    with ResultFolder(target) as folder:
        pass
    assert folder.final == target and list(tmp_path.iterdir()) == []


def test_the_current_folder_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(OutputError, match="folder of their own"):
        ResultFolder(".")
    with pytest.raises(OutputError, match="folder of their own"):
        ResultFolder(tmp_path.parent)


@pytest.mark.slow
def test_simulate_rerun_keeps_the_earlier_result_and_the_users_file(tmp_path, capsys):
    problem = _short_problem(tmp_path)
    out = tmp_path / "out"
    assert main(["simulate", str(problem), "--out", str(out), "--no-plots", "--quiet"]) == 0
    first = (out / "trajectory.csv").read_bytes()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["kind"] == "simulate"  # `report` reads the folder as a simulation
    (out / "trajectory.parquet").write_text("the user's own file")
    (out / "report.html").write_text("an earlier report")
    capsys.readouterr()
    assert main(["simulate", str(problem), "--out", str(out), "--no-plots", "--quiet"]) == 0
    err = capsys.readouterr().err
    (aside,) = _siblings(out, "previous")
    assert str(aside) in err
    assert (aside / "trajectory.parquet").read_text() == "the user's own file"
    assert (aside / "trajectory.csv").read_bytes() == first
    assert sorted(p.name for p in out.iterdir()) == ["reactions.csv", "summary.json", "trajectory.csv"]
    assert (out / "trajectory.csv").read_bytes() == first  # the same seed gives the same file


@pytest.mark.slow
def test_an_interrupted_rerun_does_not_touch_the_complete_result(tmp_path, capsys, monkeypatch):
    from gaussopt.simulation import result as result_mod

    problem = _short_problem(tmp_path, duration=5.0)
    out = tmp_path / "out"
    assert main(["simulate", str(problem), "--out", str(out), "--no-plots", "--quiet"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real = result_mod.RunWriter.add
    fired = []

    def add(self, block):
        if not fired:
            fired.append(True)
            os.kill(os.getpid(), signal.SIGINT)
        return real(self, block)

    monkeypatch.setattr(result_mod.RunWriter, "add", add)
    capsys.readouterr()
    assert main(["simulate", str(problem), "--out", str(out), "--no-plots", "--quiet"]) == 130
    err = capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    (partial,) = _siblings(out, "incomplete")
    assert str(partial) in err
    assert json.loads((partial / "summary.json").read_text())["complete"] is False


def test_schema_out_onto_a_different_file_moves_it_aside(tmp_path, capsys):
    out = tmp_path / "problem.schema.json"
    out.write_text("my own notes")
    assert main(["schema", "--out", str(out)]) == 0
    (aside,) = _siblings(out, "previous")
    assert aside.read_text() == "my own notes"
    assert str(aside) in capsys.readouterr().err
    assert json.loads(out.read_text())["type"] == "object"
    assert main(["schema", "--out", str(out)]) == 0  # the same content: nothing moved
    assert len(_siblings(out, "previous")) == 1


# ---- a write failure outside `simulate`: exit 3, and no table without the file that says -----
# ---- what it is -----------------------------------------------------------------------------


def _no_space(*args, **kwargs):
    import errno

    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _failed_write_is_marked(out: Path, doc: str, err: str) -> None:
    assert "Traceback" not in err and os.strerror(28) in err.strip().splitlines()[-1], err
    info = json.loads((out / doc).read_text())
    assert info["complete"] is False and info["status"] == "write failed", info
    assert os.strerror(28) in info["message"]


@pytest.mark.slow
def test_optimize_write_failure_exits_3_with_a_summary(tmp_path, monkeypatch, capsys):
    from gaussopt.optimal import result as result_mod

    monkeypatch.setattr(result_mod, "write_json", _no_space)
    out = tmp_path / "opt"
    assert main(["optimize", "lane_change", "--out", str(out), "--no-plots", "--quiet"]) == 3
    _failed_write_is_marked(out, "summary.json", capsys.readouterr().err)
    assert (out / "voltages.csv").is_file()  # what was finished is kept, described by the summary


@pytest.mark.slow
def test_ensemble_write_failure_leaves_no_runs_without_ensemble_json(tmp_path, monkeypatch, capsys):
    from gaussopt.simulation import ensemble_result

    monkeypatch.setattr(ensemble_result, "write_json", _no_space)
    out = tmp_path / "ens"
    assert main(["simulate", str(_short_problem(tmp_path)), "--runs", "2", "--workers", "1", "--out", str(out),
                 "--no-plots", "--quiet"]) == 3
    _failed_write_is_marked(out, "ensemble.json", capsys.readouterr().err)


@pytest.mark.slow
def test_identify_write_failure_exits_3(tmp_path, monkeypatch, capsys):
    from gaussopt.estimation import result as result_mod

    monkeypatch.setattr(result_mod, "write_json", _no_space)
    out = tmp_path / "fit"
    assert main(["identify", "identify_demo", "--out", str(out), "--no-plots", "--quiet"]) == 3
    _failed_write_is_marked(out, "summary.json", capsys.readouterr().err)


@pytest.mark.slow
def test_track_runs_whose_figure_failed_is_not_complete(tmp_path, monkeypatch, capsys):
    from gaussopt.output.figures import tracking

    monkeypatch.setattr(tracking, "plot_track_ensemble", _no_space)
    out = tmp_path / "trk"
    assert main(["track", "track_rough", "--runs", "2", "--workers", "1", "--out", str(out), "--quiet"]) == 3
    _failed_write_is_marked(out, "ensemble.json", capsys.readouterr().err)
    assert (out / "runs.csv").is_file() and not (out / "ensemble_errors.png").exists()


def test_every_result_document_says_its_kind(tmp_path):
    """``report`` reads a folder by the ``kind`` its summary.json (ensemble.json) declares."""
    from gaussopt.output.report import folder_kind

    problem = _short_problem(tmp_path)
    for args, doc, kind in ((["simulate", str(problem), "--no-plots"], "summary.json", "simulate"),
                            (["simulate", str(problem), "--runs", "2", "--workers", "1", "--no-plots"],
                             "ensemble.json", "ensemble")):
        out = tmp_path / kind
        assert main([*args, "--out", str(out), "--quiet"]) == 0
        assert json.loads((out / doc).read_text())["kind"] == kind
        assert folder_kind(out) == kind


def test_documents_name_the_folder_the_result_is_in(tmp_path):
    target = tmp_path / "run"
    with ResultFolder(target) as folder:
        (folder.path / "summary.json").write_text(json.dumps({"message": f"{folder.path / 'a.csv'}: cannot write it"}))
        folder.settle(False)
    assert json.loads((target / "summary.json").read_text())["message"] == f"{target / 'a.csv'}: cannot write it"
