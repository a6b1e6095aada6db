"""Load spectra wired into the commands: ``F_susp`` in a road run's ``reactions.csv``
(against the identity sum of the normal loads = weight + suspension force, eq. 17), the
spectra a ``simulate`` run with a ``spectra`` section writes (against an independent count
on its own ``reactions.csv``, all rows, before ``--every``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import rainflow
import yaml

from gaussopt.cli import main
from gaussopt.output.tables import read_table
from gaussopt.problem import load_problem
from gaussopt.problem.files import resolve_problem

DEL_REL_TOL = 1e-9
"""DELs against an independent count on the same rows (the contract's bound)."""
LOAD_REL_TOL = 1e-9
"""N1 + N2 + N_casters - W against F_susp, relative to W (rounding of the load split)."""


def independent_del(x: np.ndarray, m: float, n_ref: float) -> float:
    """(sum n_i S_i^m / N_ref)^(1/m) from the rainflow package's counts of the whole series."""
    total = sum(n * s**m for s, n in rainflow.count_cycles(np.asarray(x, dtype=float).tolist()))
    return (total / n_ref) ** (1.0 / m)


@pytest.fixture(scope="module")
def road_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wiring") / "rough_road"
    assert main(["simulate", "rough_road", "--out", str(out), "--quiet", "--no-plots"]) == 0
    return out


@pytest.mark.slow
def test_a_road_runs_reactions_hold_the_suspension_force(road_run):
    rows = read_table(road_run, "reactions")
    assert "F_susp" in rows
    weight = sum(load_problem(resolve_problem("rough_road")).robot.static_loads())
    total = rows["N1"] + rows["N2"] + rows["N_casters"]
    assert np.max(np.abs(total - weight - rows["F_susp"])) <= LOAD_REL_TOL * weight
    assert np.ptp(rows["F_susp"]) > 0.01 * weight  # the bumps load the suspension


@pytest.mark.slow
def test_default_reactions_of_a_road_run_count(road_run, tmp_path):
    out = tmp_path / "sp"
    assert main(["spectra", str(road_run), "--out", str(out), "--quiet"]) == 0
    doc = json.loads((out / "spectra.json").read_text(encoding="utf-8"))["spectra"]
    rows = read_table(road_run, "reactions")
    assert "F_susp" in doc["del"]
    assert doc["del"]["F_susp"]["3"] == pytest.approx(independent_del(rows["F_susp"], 3.0, 1e6), rel=DEL_REL_TOL)


def test_a_flat_run_has_no_suspension_column(tmp_path):
    out = tmp_path / "flat"
    assert main(["simulate", "straight", "--out", str(out), "--quiet", "--no-plots"]) == 0
    header = (out / "reactions.csv").read_text(encoding="utf-8").splitlines()[0].split(",")
    assert "F_susp" not in header


# ---- simulate with a spectra section --------------------------------------------------------

SECTION = {"reactions": ["F_susp", "R12", "N1"], "wohler_exponents": [3, 5], "bins": 16, "from": 0.5}


def _road_problem(tmp_path: Path, spectra: dict, duration: float = 2.0) -> Path:
    raw = yaml.safe_load(resolve_problem("rough_road").read_text(encoding="utf-8"))
    raw["simulation"]["duration"] = duration
    raw["spectra"] = spectra
    path = tmp_path / "spectra_road.yaml"
    path.write_text(yaml.safe_dump(raw), encoding="utf-8")
    return path


@pytest.mark.slow
def test_simulate_writes_the_spectra_of_every_row(tmp_path):
    path = _road_problem(tmp_path, SECTION)
    full, thin = tmp_path / "full", tmp_path / "thin"
    assert main(["simulate", str(path), "--out", str(full), "--quiet"]) == 0
    assert main(["simulate", str(path), "--out", str(thin), "--quiet", "--no-plots", "--every", "7"]) == 0
    doc = json.loads((full / "summary.json").read_text(encoding="utf-8"))["spectra"]
    rows = read_table(full, "reactions")
    keep = rows["t"] >= 0.5
    for r in SECTION["reactions"]:
        x = np.hypot(rows["R12_x"], rows["R12_y"])[keep] if r == "R12" else rows[r][keep]
        for m in ("3", "5"):
            assert doc["del"][r][m] == pytest.approx(independent_del(x, float(m), 1e6), rel=DEL_REL_TOL), (r, m)
    assert doc["rows"] == int(np.sum(keep))
    # --every thins the tables, not the counting
    assert json.loads((thin / "summary.json").read_text(encoding="utf-8"))["spectra"]["del"] == doc["del"]
    for name in ("spectra.csv", "range_mean.csv", "psd.csv", "road_psd.csv", "spectra_exceedance.png",
                 "spectra_psd.png", "road_psd.png"):
        assert (full / name).is_file(), name
    assert not (thin / "spectra_psd.png").exists()
    assert (full / "spectra.csv").read_text(encoding="utf-8").splitlines()[0] == "reaction,range_low,range_high,cycles"
    # the report's spectra section shows the summary's DELs
    assert main(["report", str(full), "--quiet"]) == 0
    md = (full / "report.md").read_text(encoding="utf-8")
    assert "## Load spectra" in md and "spectra_exceedance.png" in md
    line = next(x for x in md.splitlines() if x.startswith("| F_susp |"))
    assert f"{doc['del']['F_susp']['3']:.6g}" in line


def test_a_start_after_the_end_is_refused_before_the_run(tmp_path, capsys):
    path = _road_problem(tmp_path, dict(SECTION, **{"from": 3.0}))
    assert main(["simulate", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "spectra.from" in err, err
    assert not (tmp_path / "o" / "summary.json").exists()


# ---- ensembles ---------------------------------------------------------------------------------


@pytest.mark.slow
def test_ensemble_dels_per_run_pooled_and_the_same_for_any_worker_count(tmp_path):
    import csv

    from gaussopt.simulation import realisation as rel
    from gaussopt.simulation.reactions import reaction_columns

    path = _road_problem(tmp_path, SECTION, duration=1.5)
    one, two = tmp_path / "one", tmp_path / "two"
    assert main(["simulate", str(path), "--runs", "3", "--workers", "1", "--out", str(one), "--quiet"]) == 0
    assert main(["simulate", str(path), "--runs", "3", "--workers", "2", "--out", str(two), "--quiet",
                 "--no-plots"]) == 0
    for name in ("spectra.csv", "range_mean.csv"):
        assert (one / name).read_bytes() == (two / name).read_bytes(), name
    a = json.loads((one / "ensemble.json").read_text(encoding="utf-8"))["spectra"]
    b = json.loads((two / "ensemble.json").read_text(encoding="utf-8"))["spectra"]
    assert a == b
    runs = list(csv.DictReader((one / "runs.csv").open(encoding="utf-8")))
    runs2 = list(csv.DictReader((two / "runs.csv").open(encoding="utf-8")))
    names = [k for k in runs[0] if k.startswith("del_")]
    assert set(names) == {f"del_{r}_m{m}" for r in SECTION["reactions"] for m in ("3", "5")}
    assert all(x[k] == y[k] for x, y in zip(runs, runs2) for k in names)
    problem = load_problem(path)
    for row in runs:  # each run's DEL against an independent count on its own full reactions
        sim, result = rel.simulate_realisation(problem, int(row["seed"]))
        rc = reaction_columns(sim, result)
        keep = rc["t"] >= SECTION["from"]
        for r in ("F_susp", "R12"):
            x = np.hypot(rc["R12_x"], rc["R12_y"])[keep] if r == "R12" else rc[r][keep]
            assert float(row[f"del_{r}_m3"]) == pytest.approx(independent_del(x, 3.0, 1e6), rel=DEL_REL_TOL)
    # the pooled DEL of runs of one reference each: the M-th power mean of the runs' DELs
    for m in ("3", "5"):
        v = np.array([float(row[f"del_F_susp_m{m}"]) for row in runs])
        assert a["del"]["F_susp"][m] == pytest.approx(np.mean(v ** float(m)) ** (1 / float(m)), rel=1e-12)
        d = a["del_distribution"]["F_susp"][m]
        assert d["n"] == 3 and d["mean"] == pytest.approx(v.mean(), rel=1e-12)
        assert d["ci_low"] < d["mean"] < d["ci_high"]
    assert (one / "spectra_exceedance.png").is_file() and (one / "spectra_del.png").is_file()
    assert main(["report", str(one), "--quiet"]) == 0
    md = (one / "report.md").read_text(encoding="utf-8")
    assert "## Load spectra" in md and "Damage-equivalent loads across the runs" in md and "spectra_del.png" in md


# ---- physics -----------------------------------------------------------------------------------

SCALING_REL_TOL = 0.01
"""Doubling the road doubles the DEL of F_susp on a linear suspension (the issue's 1 %: the
planar motion, and with it where the road is met, feels the loads through friction)."""
FLAT_CYCLES_REL = 1e-9
"""On a flat road F_susp is rounding: its largest range below this share of the weight."""


def _iso_problem(tmp_path: Path, klass: str, name: str) -> Path:
    raw = yaml.safe_load(resolve_problem("rough_road").read_text(encoding="utf-8"))
    raw["simulation"]["duration"] = 3.0
    raw["disturbances"]["road"] = {"suspension": {"stiffness": 2.0e5, "damping": 2.0e3}, "kind": "iso8608",
                                   "class": klass, "length": 30.0}
    raw["spectra"] = {"reactions": ["F_susp", "N1", "N2"], "wohler_exponents": [3, 5, 10], "from": 0.5}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(raw), encoding="utf-8")
    return path


@pytest.mark.slow
def test_one_iso8608_class_step_doubles_the_del_of_the_suspension_force(tmp_path):
    dels, lowest, heights = {}, {}, {}
    for klass in ("B", "C"):
        out = tmp_path / klass
        assert main(["simulate", str(_iso_problem(tmp_path, klass, klass)), "--out", str(out), "--quiet",
                     "--no-plots"]) == 0
        dels[klass] = json.loads((out / "summary.json").read_text(encoding="utf-8"))["spectra"]["del"]["F_susp"]
        rows = read_table(out, "reactions")
        lowest[klass] = min(rows["N1"].min(), rows["N2"].min())
        heights[klass] = read_table(out, "trajectory")["h"]
    assert min(lowest.values()) > 0.0  # the wheels never lose contact: the suspension stays linear
    # one class step is a factor 2 in amplitude (the same phases: the same seed)
    scale = np.max(np.abs(heights["B"]))
    assert scale > 0.0 and np.max(np.abs(heights["C"] - 2.0 * heights["B"])) <= 0.01 * scale
    for m in ("3", "5", "10"):
        assert dels["C"][m] / dels["B"][m] == pytest.approx(2.0, rel=SCALING_REL_TOL), m


@pytest.mark.slow
def test_a_flat_road_gives_no_cycles_in_the_suspension_force(tmp_path):
    raw = yaml.safe_load(resolve_problem("rough_road").read_text(encoding="utf-8"))
    raw["simulation"]["duration"] = 2.0
    raw["disturbances"]["road"] = {"suspension": {"stiffness": 2.0e5, "damping": 2.0e3}, "kind": "table",
                                   "s": [0.0, 50.0], "h": [0.0, 0.0]}
    raw["spectra"] = {"reactions": ["F_susp"], "bins": 8}
    path = tmp_path / "flat.yaml"
    path.write_text(yaml.safe_dump(raw), encoding="utf-8")
    out = tmp_path / "flat"
    assert main(["simulate", str(path), "--out", str(out), "--quiet", "--no-plots"]) == 0
    doc = json.loads((out / "summary.json").read_text(encoding="utf-8"))["spectra"]
    weight = sum(load_problem(path).robot.static_loads())
    import csv

    rows = list(csv.DictReader((out / "spectra.csv").open(encoding="utf-8")))
    top = max([float(r["range_high"]) for r in rows if float(r["cycles"]) > 0], default=0.0)
    assert top <= FLAT_CYCLES_REL * weight, top
    assert doc["del"]["F_susp"]["3"] <= FLAT_CYCLES_REL * weight


# ---- track -------------------------------------------------------------------------------------


@pytest.mark.slow
def test_track_writes_the_spectra_of_the_tracked_run(tmp_path):
    from test_track import CIRCLE

    data = yaml.safe_load(yaml.safe_dump(CIRCLE))
    data["spectra"] = {"reactions": ["N1", "R12", "M12"], "wohler_exponents": [3, 5], "bins": 16, "from": 0.5}
    path = tmp_path / "circle_spectra.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    out = tmp_path / "track"
    assert main(["track", str(path), "--out", str(out), "--quiet", "--no-plots"]) == 0
    doc = json.loads((out / "summary.json").read_text(encoding="utf-8"))["spectra"]
    rows = read_table(out, "reactions")
    keep = rows["t"] >= 0.5
    for r in ("N1", "R12", "M12"):
        x = np.hypot(rows["R12_x"], rows["R12_y"])[keep] if r == "R12" else rows[r][keep]
        for m in ("3", "5"):
            assert doc["del"][r][m] == pytest.approx(independent_del(x, float(m), 1e6), rel=DEL_REL_TOL), (r, m)
    for name in ("spectra.csv", "range_mean.csv", "psd.csv"):
        assert (out / name).is_file(), name


# ---- identify ----------------------------------------------------------------------------------


@pytest.mark.slow
def test_identify_writes_the_spectra_along_the_log(tmp_path):
    source = resolve_problem("identify_demo")
    data = yaml.safe_load(source.read_text(encoding="utf-8"))
    data["spectra"] = {"reactions": ["N1", "M12", "F_lat"], "wohler_exponents": [3], "bins": 8}
    log = data["identify"]["log"]
    data["identify"]["log"] = str((source.parent / log).resolve())
    path = tmp_path / "identify_spectra.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    out = tmp_path / "id"
    assert main(["identify", str(path), "--out", str(out), "--quiet", "--no-plots"]) == 0
    doc = json.loads((out / "summary.json").read_text(encoding="utf-8"))["spectra"]
    rows = read_table(out, "reactions")
    for r in ("N1", "M12", "F_lat"):
        want = independent_del(rows[r], 3.0, 1e6)
        assert doc["del"][r]["3"] == pytest.approx(want, rel=DEL_REL_TOL, abs=1e-12 * (1.0 + want)), r
    assert (out / "spectra.csv").is_file() and (out / "range_mean.csv").is_file()


# ---- the hysteresis gate at rounding ------------------------------------------------------------

GATED_REL_TOL = 1e-9
"""Gated against ungated DELs on real signals (the gate moves an extreme by less than
1e-12 of the weight)."""


@pytest.mark.slow
def test_the_rounding_gate_keeps_real_signals_and_drops_rounding(road_run):
    from gaussopt.fatigue import LoadSpectra, rounding_gates
    from gaussopt.problem.specs import SpectraSpec

    weight = sum(load_problem(resolve_problem("rough_road")).robot.static_loads())
    rows = read_table(road_run, "reactions")
    reactions = ("F_susp", "N1", "R12", "F_trac1")
    spec = SpectraSpec(reactions, (3.0, 5.0, 10.0), 1e6, None, 16, 0.0)
    gated, plain = LoadSpectra(spec, reactions, gates=rounding_gates(weight, reactions)), LoadSpectra(spec, reactions)
    for acc in (gated, plain):
        for a in range(0, len(rows["t"]), 1000):  # in blocks, as a run feeds them
            acc.feed({k: v[a:a + 1000] for k, v in rows.items()})
    g, p = gated.finish(), plain.finish()
    for r in reactions:
        for m in ("3", "5", "10"):
            assert p.del_[r][m] > 0.0
            assert g.del_[r][m] == pytest.approx(p.del_[r][m], rel=GATED_REL_TOL), (r, m)
    # rounding: a signal at 1e-14 N has thousands of turning points, gated it has none but its start
    rng = np.random.default_rng(5)
    noise = {"t": np.arange(20000) * 1e-3, "F_lat": 1e-14 * rng.standard_normal(20000)}
    spec = SpectraSpec(("F_lat",), (3.0,), 1e6, None, 16, 0.0)
    gated, plain = LoadSpectra(spec, ("F_lat",), gates=rounding_gates(weight, ("F_lat",))), LoadSpectra(spec, ("F_lat",))
    for acc in (gated, plain):
        acc.feed(noise)
    g, p = gated.finish(), plain.finish()
    assert p.spectra["F_lat"].cycles > 5000
    assert g.spectra["F_lat"].cycles < 100 and g.del_["F_lat"]["3"] <= p.del_["F_lat"]["3"] <= 1e-12
