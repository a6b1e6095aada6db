"""``gaussopt report`` on a ``track --runs`` folder: a page of its own (settings, the
distributions in mm and ms, the plan, the runs), from a folder made here with numbers unlike
any shipped run."""

from __future__ import annotations

import json
import re

from gaussopt.cli import main
from gaussopt.output.report import folder_kind


def _track_ensemble_folder(path):
    path.mkdir()
    dist = {"n": 3, "mean": 0.0123, "std": 0.0004, "min": 0.0118, "p5": 0.0119, "p50": 0.0122,
            "p95": 0.0128, "max": 0.0129}
    doc = {"kind": "track_ensemble", "name": "other_robot", "controller": "lqr", "solver": None,
           "runs": 3, "requested": 3, "complete": True, "seed": 11, "workers": 2, "succeeded": 3,
           "failed": 0, "diverged": 0, "deadline_misses": 1, "failed_solves": 0,
           "distributions": {"rms_m": dist, "solve_p95_s": {**dist, "mean": 0.00042}},
           "improvement_rms": {"n": 3, "mean": 41.5},
           "plan": {"source": "optimize", "status": "Solve_Succeeded", "duration_s": 7.5}}
    (path / "ensemble.json").write_text(json.dumps(doc), encoding="utf-8")
    (path / "runs.csv").write_text("run,seed,success,status,rms_m\n0,5,1,completed,0.0118\n"
                                   "1,6,1,completed,0.0122\n2,7,1,completed,0.0129\n", encoding="utf-8")
    return path


def test_report_writes_a_track_ensemble_page(tmp_path, capsys):
    folder = _track_ensemble_folder(tmp_path / "tr")
    assert folder_kind(folder) == "track_ensemble"
    assert main(["report", str(folder)]) == 0
    assert "track_ensemble" in capsys.readouterr().out
    md = (folder / "report.md").read_text(encoding="utf-8")
    html = (folder / "report.html").read_text(encoding="utf-8")
    assert "other_robot" in md and "other_robot" in html
    row = next(line for line in md.splitlines() if line.startswith("| rms_m "))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "mm" and float(cells[3]) == 12.3 and float(cells[-1]) == 12.9  # 0.0123 m in mm
    solve = next(line for line in md.splitlines() if line.startswith("| solve_p95_s "))
    assert [c.strip() for c in solve.strip("|").split("|")][1:4] == ["ms", "3", "0.42"]
    assert re.search(r"\| deadline_misses \| 1 \|", md)
    assert md.count("| completed |") == 3 and "Solve_Succeeded" in md


def test_a_track_ensemble_folder_without_runs_is_one_line(tmp_path, capsys):
    folder = _track_ensemble_folder(tmp_path / "tr")
    (folder / "runs.csv").unlink()
    assert main(["report", str(folder)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "runs.csv" in err[0]
    assert not (folder / "report.html").exists()
