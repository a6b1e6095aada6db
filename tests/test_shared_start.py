"""The start that an ensemble's realisations share (:mod:`gaussopt.simulation.shared_start`):
a run resumed from it gives the numbers of the run computed from its own start (to 1e-12 of
each quantity's scale; the states and loads to the bit), it is refused where the road is not
flat under the start (then the run is computed in full), and ``ensemble.json`` counts both.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from gaussopt.cli import main
from gaussopt.problem import load_problem, resolve_problem
from gaussopt.simulation import jobs
from gaussopt.simulation import realisation as rel
from gaussopt.simulation import reduction as red
from gaussopt.simulation import shared_start as sh
from gaussopt.simulation.disturbances import SampledRoad


def rough(path: Path, duration: float = 1.5, whole: dict | None = None, **road) -> Path:
    """The shipped rough_road, shorter, its road changed by ``road`` (or ``whole``: another
    road with the same suspension)."""
    data = yaml.safe_load(resolve_problem("rough_road").read_text())
    data["name"] = path.stem
    data["simulation"]["duration"] = duration
    if whole is not None:
        data["disturbances"]["road"] = {"suspension": data["disturbances"]["road"]["suspension"], **whole}
    data["disturbances"]["road"].update(road)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def both_ways(problem_file: Path, runs: int, seed: int = 3):
    pf = rel.ProblemFile.read(problem_file)
    spec = load_problem(problem_file).simulation
    tb = red.band_times(spec.duration, spec.dt)
    out = []
    for k in range(runs):
        job = rel.RunJob(pf, k, jobs.realisation_seed(seed, k), tb, rel.PeakWindow.parse("all"))
        out.append((rel.run_realisation(job), rel.run_realisation(job, share_start=False)))
    return out


def assert_close(a: rel.RunOutcome, b: rel.RunOutcome) -> None:
    assert (a.success, a.status, a.t_final) == (b.success, b.status, b.t_final)
    for kind in ("bands", "peaks", "least", "final"):
        for q, vb in getattr(b, kind).items():
            va, vb = np.asarray(getattr(a, kind)[q], float), np.asarray(vb, float)
            scale = max(float(np.nanmax(np.abs(vb))), 1e-300)
            assert np.allclose(va, vb, rtol=0, atol=1e-12 * scale, equal_nan=True), (kind, q)


def test_a_resumed_run_is_the_run_from_its_own_start(tmp_path):
    """rough_road: its first bump at 1 m, the start from rest at s < 1 um: every run resumes,
    and gives the full computation's numbers: the states, speeds, currents and loads to the
    bit, the heave and the suspension force to 1e-12 of their scale (the reference road is
    flat; the realisation's differs from it by the spline's ringing, about 1e-21 m there)."""
    pairs = both_ways(rough(tmp_path / "rough_1500.yaml"), 3)
    for a, b in pairs:
        assert (a.start, b.start) == ("reused", "fallback")
        assert_close(a, b)
        for q in ("V", "Omega", "N1", "N2", "F_lat", "R12"):
            assert np.array_equal(a.bands[q], b.bands[q], equal_nan=True), q
        assert a.final == b.final and a.peaks == b.peaks and a.least == b.least


@pytest.mark.parametrize("road", [{"start": 0.0}, {"start": 0.02}],
                         ids=["bump at the start", "bump a sample ahead"])
def test_a_road_that_is_not_flat_under_the_start_is_computed_in_full(tmp_path, road):
    """A bump at s = 0 (the disturbance acts from t = 0), or one sample ahead (its spline
    rings under the start far above rounding): no run resumes, and the numbers are those
    of the full computation, to the bit."""
    for a, b in both_ways(rough(tmp_path / "bumpy.yaml", duration=0.5, **road), 2):
        assert (a.start, b.start) == ("fallback", "fallback")
        assert a.final == b.final and a.peaks == b.peaks
        for q in a.bands:
            assert np.array_equal(a.bands[q], b.bands[q], equal_nan=True), q


def test_an_iso8608_road_differs_from_the_start_and_a_table_is_shared(tmp_path):
    """An ISO 8608 road has slopes from s = 0 on: computed in full. A table road (no random
    part) is the same in every realisation: resumed, and the same bits as in full."""
    iso = rough(tmp_path / "iso.yaml", 0.4, {"kind": "iso8608", "class": "C", "length": 5.0})
    table = rough(tmp_path / "table.yaml", 0.8, {"kind": "table", "s": [0.0, 0.1, 0.15, 5.0],
                                                 "h": [0.0, 0.0, 0.01, 0.01]})
    for path, how in ((iso, "fallback"), (table, "reused")):
        for a, b in both_ways(path, 2):
            assert (a.start, b.start) == (how, "fallback"), path.name
            assert a.final == b.final and a.peaks == b.peaks and a.least == b.least
            for q in a.bands:
                assert np.array_equal(a.bands[q], b.bands[q], equal_nan=True), (path.name, q)


def test_the_flatness_bound_holds_the_road_everywhere_it_reads(tmp_path):
    """The bounds of |h| and |h'| over a stretch (from the pieces' coefficients) are at
    least the road's own heights and slopes, evaluated densely there."""
    problem = load_problem(rough(tmp_path / "r.yaml"))
    sim, _ = rel.make_realisation(problem, 11)
    road = sim.road
    assert isinstance(road, SampledRoad)
    for lo, hi in ((0.0, 1e-6), (0.0, 0.3), (0.5, 0.9), (0.9, 1.3)):
        hb, db = sh._piece_bounds(road, lo, hi)
        s = np.linspace(lo, hi, 2001)
        assert np.abs(road.height(s)).max() <= hb * (1 + 1e-12)
        assert np.abs(road.slope(s)).max() <= db * (1 + 1e-12)
    # ahead of the first bump (1 m) the ringing decays away from it, as 0.43 per sample
    near, far = sh._piece_bounds(road, 0.8, 0.8)[0], sh._piece_bounds(road, 0.0, 0.0)[0]
    assert far < 1e-20 < 1e-10 < near


def test_the_counts_in_ensemble_json_and_the_bytes_whatever_the_workers(tmp_path):
    """rough_road, shorter: 4 runs resume; the same numbers with 1 and 2 workers. A road with
    a bump at the start: 4 fallbacks."""
    flat = rough(tmp_path / "flat_start.yaml", duration=0.6)
    outs = []
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        assert main(["simulate", str(flat), "--runs", "4", "--seed", "2", "--workers", str(workers), "--out",
                     str(out), "--quiet", "--no-plots"]) == 0
        info = json.loads((out / "ensemble.json").read_text())
        assert info["shared_start"] == {"reused": 4, "fallback": 0}
        outs.append(out)
    assert (outs[0] / "ensemble.csv").read_bytes() == (outs[1] / "ensemble.csv").read_bytes()
    cols = lambda p: [line.rsplit(",", 1)[0] for line in (p / "runs.csv").read_text().splitlines()]  # noqa: E731
    assert cols(outs[0]) == cols(outs[1])  # (all but wall_time_s, the last column)
    bumpy = rough(tmp_path / "bumpy.yaml", duration=0.3, start=0.0)
    out = tmp_path / "bumpy"
    assert main(["simulate", str(bumpy), "--runs", "4", "--seed", "2", "--workers", "1", "--out", str(out),
                 "--quiet", "--no-plots"]) == 0
    assert json.loads((out / "ensemble.json").read_text())["shared_start"] == {"reused": 0, "fallback": 4}


def test_an_ensemble_without_a_road_shares_its_start(tmp_path):
    """load_jump (a payload that lands at a fixed time, no road): every realisation is the
    same problem, so every run resumes, with the full computation's numbers to the bit."""
    pairs = both_ways(resolve_problem("load_jump"), 2)
    for a, b in pairs:
        assert (a.start, b.start) == ("reused", "fallback")
        assert a.final == b.final and a.peaks == b.peaks and all(
            np.array_equal(a.bands[q], b.bands[q], equal_nan=True) for q in a.bands)
    assert math.isfinite(pairs[0][0].t_final)
