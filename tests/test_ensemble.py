"""Ensembles (``gaussopt simulate --runs N``): the same seed gives the same numbers whatever
the number of workers, the order in which runs finish, or the executor (process pool or a
Dask cluster); different seeds differ; the statistics converge like 1/sqrt(N); a failed
run is recorded, not fatal, and makes the exit code 3.

The runs are short: a problem file derived from the shipped ``rough_road.yaml`` with 1 s of
driving over 3 m of road whose bumps start at once (0.05 m, every 0.25 m), so that every
realisation meets several random bumps.
"""

from __future__ import annotations

import csv
import importlib
import importlib.util
import io
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from gaussopt.simulation import ensemble as ens
from gaussopt.simulation import jobs
from gaussopt.simulation import realisation as rel
from gaussopt.simulation import reduction as red
from gaussopt.cli import main
from gaussopt.problem import load_problem, resolve_problem
from gaussopt.runtime.progress import TextProgress

from helpers import assert_same_quantity, subprocess_env

SEED = 5
RUNS = 6


def small_problem(path: Path, **simulation) -> Path:
    data = yaml.safe_load(resolve_problem("rough_road").read_text())
    data["name"] = "rough_short"
    data["simulation"].update({"duration": 1.0, **simulation})
    data["disturbances"]["road"].update(length=3.0, start=0.05, spacing={"mean": 0.25, "std": 0.08})
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def problem_file(tmp_path_factory) -> Path:
    return small_problem(tmp_path_factory.mktemp("ensemble") / "rough_short.yaml")


@pytest.fixture(scope="module")
def reference(problem_file, tmp_path_factory) -> Path:
    """The ensemble (SEED, RUNS) run in this process (--workers 1), with plots."""
    out = tmp_path_factory.mktemp("reference")
    assert main(["simulate", str(problem_file), "--runs", str(RUNS), "--seed", str(SEED),
                 "--workers", "1", "--out", str(out), "--quiet"]) == 0
    return out


def runs_table(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def seeded_part(path: Path) -> str:
    """runs.csv without its last column, wall_time_s (the only one that is not a function
    of the seed), as text."""
    header, rows = runs_table(path)
    assert header[-1] == "wall_time_s"
    return "\n".join(",".join(r[:-1]) for r in [header, *rows])


def assert_same_numbers(a: Path, b: Path) -> None:
    assert (a / "ensemble.csv").read_bytes() == (b / "ensemble.csv").read_bytes()
    assert seeded_part(a / "runs.csv") == seeded_part(b / "runs.csv")
    ja, jb = (json.loads((d / "ensemble.json").read_text()) for d in (a, b))
    assert ja["peaks"] == jb["peaks"] and ja["final"] == jb["final"]


# ---- seeds ------------------------------------------------------------------------------


def test_realisation_seeds_depend_on_seed_and_index_only():
    for N in (3, 40):
        children = np.random.SeedSequence(SEED).spawn(N)
        assert [jobs.realisation_seed(SEED, k) for k in range(3)] == [
            int(c.generate_state(1)[0]) for c in children[:3]
        ]
    seeds = {jobs.realisation_seed(s, k) for s in range(4) for k in range(50)}
    assert len(seeds) == 200


@pytest.mark.slow
def test_outputs(reference):
    header, rows = runs_table(reference / "runs.csv")
    assert header[:4] == ["run", "seed", "success", "status"]
    assert {"F_lat_peak", "R12_peak", "M12_peak", "i1_peak", "i2_peak",
            "x_final", "y_final", "psi_final", "V_final", "wall_time_s"} <= set(header)
    # what the road changes, and the window of the peaks
    assert {"N1_peak", "N2_peak", "z_peak", "F_susp_peak", "N1_min", "N2_min", "peak_from_s",
            "peak_to_s"} <= set(header)
    assert [r[0] for r in rows] == [str(k) for k in range(RUNS)]
    assert [int(r[1]) for r in rows] == [jobs.realisation_seed(SEED, k) for k in range(RUNS)]
    assert all(r[2:4] == ["1", "completed"] for r in rows)
    from gaussopt.output.tables import read_csv

    bands = read_csv(reference / "ensemble.csv")
    for q in rel.BAND_QUANTITIES:
        lo, p25, mid, p75, hi = (bands[f"{q}_p{p}"] for p in red.PERCENTILES)
        assert np.all(lo <= p25) and np.all(p25 <= mid) and np.all(mid <= p75) and np.all(p75 <= hi)
        assert np.all((lo <= bands[f"{q}_mean"] + 1e-12 * (1 + abs(hi))) & (bands[f"{q}_mean"] <= hi + 1e-12 * (1 + abs(hi))))
    assert bands["t"][0] == 0.0 and bands["t"][-1] == pytest.approx(1.0)
    assert len(bands["t"]) <= red.BAND_POINTS
    for q in ("N1", "N2", "z", "F_susp"):
        assert f"{q}_mean" in bands and np.ptp(bands[f"{q}_p95"]) > 0  # the road moves them
    info = json.loads((reference / "ensemble.json").read_text())
    assert (info["runs"], info["seed"], info["workers"], info["failed"]) == (RUNS, SEED, 1, 0)
    assert (info["complete"], info["status"], info["requested_runs"]) == (True, "completed", RUNS)
    assert info["name"] == "rough_short" and info["wall_time_s"] > 0
    assert info["steps_per_run"] == 1000 and info["steps_per_s"] > 0
    for q in rel.PEAK_QUANTITIES:
        d = info["peaks"][q]
        assert d["n"] == RUNS and d["min"] <= d["p50"] <= d["max"]
    for q in rel.LEAST_QUANTITIES:
        d = info["least"][q]
        assert d["n"] == RUNS and d["max"] <= info["peaks"][q]["min"]
    # a straight run: no lateral force and no moment about A, but rounding; R12 is real
    assert info["peaks"]["F_lat"]["zero_to_rounding"] and info["peaks"]["M12"]["zero_to_rounding"]
    assert not info["peaks"]["R12"]["zero_to_rounding"]
    for name in ("ensemble_bands.png", "ensemble_loads.png", "ensemble_peaks.png"):
        assert (reference / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_same_seed_same_numbers_with_two_workers(problem_file, reference, tmp_path):
    assert main(["simulate", str(problem_file), "--runs", str(RUNS), "--seed", str(SEED),
                 "--workers", "2", "--out", str(tmp_path), "--quiet", "--no-plots"]) == 0
    assert_same_numbers(reference, tmp_path)
    assert json.loads((tmp_path / "ensemble.json").read_text())["workers"] == 2


@pytest.mark.slow
def test_different_seeds_differ(problem_file, reference, tmp_path):
    assert main(["simulate", str(problem_file), "--runs", str(RUNS), "--seed", str(SEED + 1),
                 "--workers", "1", "--out", str(tmp_path), "--quiet", "--no-plots"]) == 0
    (h, a), (_, b) = runs_table(reference / "runs.csv"), runs_table(tmp_path / "runs.csv")
    col = h.index("V_final")
    va, vb = (np.array([float(r[col]) for r in rows]) for rows in (a, b))
    assert np.all(va != vb)
    # the roads differ, so do the final speeds within one ensemble
    assert len(set(va)) == RUNS


# ---- Dask --------------------------------------------------------------------------------


@pytest.mark.slow
def test_dask_cluster_gives_the_same_numbers(problem_file, reference, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        code = main(["simulate", str(problem_file), "--runs", str(RUNS), "--seed", str(SEED),
                     "--scheduler", cluster.scheduler_address, "--out", str(tmp_path), "--quiet",
                     "--no-plots"])
    assert code == 0
    assert_same_numbers(reference, tmp_path)
    info = json.loads((tmp_path / "ensemble.json").read_text())
    assert info["scheduler"].startswith("tcp://") and info["workers"] == 2


def test_scheduler_without_dask_is_bad_input(problem_file, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails
    code = main(["simulate", str(problem_file), "--runs", "2", "--scheduler", "tcp://127.0.0.1:8786",
                 "--out", str(tmp_path)])
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert code == 2
    assert len(err) == 1 and "dask" in err[0]


# ---- statistics ---------------------------------------------------------------------------


@pytest.mark.slow
def test_statistics_converge_like_one_over_sqrt_n(problem_file):
    """The final speed V(1 s) of 128 realisations. If the runs are independent draws, the
    mean of n of them scatters with the standard deviation sigma / sqrt(n): over disjoint
    blocks of n = 1, 2, ..., 32 runs, the variance of the block means falls like 1/n (a
    slope of -1 on log-log axes, fitted with the blocks' degrees of freedom as weights;
    five seeds gave -0.87 ... -1.19, so [-1.4, -0.6] keeps away from both no convergence,
    0, and 1/N, -2). With seeds that repeated a road, or runs that shared one, it would
    not. The blocks of 8 alone (16 of them) scatter like sigma / sqrt(8) within a factor
    1.6 (chi-square with 15 degrees of freedom: a 0.1 % test)."""
    big = ens.run_ensemble(problem_file, 128, seed=11, workers=2)
    assert big.success
    v = np.array([r.final["V"] for r in big.runs])
    sigma = v.std(ddof=1)
    assert sigma > 1e-5  # the road matters: ~1e-3 m/s here
    n = np.array([1, 2, 4, 8, 16, 32])
    var = np.array([v.reshape(-1, k).mean(axis=1).var(ddof=1) for k in n])
    slope = np.polyfit(np.log(n), np.log(var), 1, w=np.sqrt(len(v) / n - 1))[0]
    assert -1.4 < slope < -0.6, slope
    assert 1 / 1.6 < math.sqrt(var[3]) / (sigma / math.sqrt(8)) < 1.6
    # N = 8 vs N = 32: the ensembles are the first 8 and 32 runs of the 128; the standard
    # error of the mean in ensemble.json shrinks about like 1/sqrt(N)
    small = ens.run_ensemble(problem_file, 8, seed=11, workers=1)
    assert [r.final["V"] for r in small.runs] == list(v[:8])
    sem8 = small.summary()["final"]["V"]["sem"]
    sem32 = red.distribution(v[:32])["sem"]
    sem128 = big.summary()["final"]["V"]["sem"]
    assert sem128 < sem32 < sem8
    assert 0.5 < (sem32 / sem8) / 0.5 < 2 and 0.5 < (sem128 / sem8) / 0.25 < 2


# ---- failures -------------------------------------------------------------------------------


def test_diverging_runs_are_recorded_and_exit_3(tmp_path, capsys):
    bad = small_problem(tmp_path / "bad.yaml", dt=0.05)  # 10 L/R: RK4 on the currents diverges
    out = tmp_path / "out"
    code = main(["simulate", str(bad), "--runs", "3", "--workers", "1", "--out", str(out), "--quiet"])
    assert code == 3
    header, rows = runs_table(out / "runs.csv")
    assert len(rows) == 3 and all(r[2:4] == ["0", "failed"] for r in rows)
    info = json.loads((out / "ensemble.json").read_text())
    assert info["failed"] == 3 and info["succeeded"] == 0
    assert "dt" in info["failed_runs"][0]["message"]
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "3 of 3 runs failed" in err[0]


@pytest.mark.slow
def test_a_broken_run_does_not_end_the_ensemble(problem_file, reference, tmp_path, monkeypatch):
    real = rel.make_realisation
    broken = jobs.realisation_seed(SEED, 2)

    def make_realisation(problem, seed):
        if seed == broken:
            raise RuntimeError("injected failure")
        return real(problem, seed)

    monkeypatch.setattr(rel, "make_realisation", make_realisation)
    code = main(["simulate", str(problem_file), "--runs", str(RUNS), "--seed", str(SEED),
                 "--workers", "1", "--out", str(tmp_path), "--quiet", "--no-plots"])
    assert code == 3
    _, rows = runs_table(tmp_path / "runs.csv")
    assert rows[2][2:4] == ["0", "error"]
    _, ref_rows = runs_table(reference / "runs.csv")
    assert [r[:-1] for k, r in enumerate(rows) if k != 2] == [r[:-1] for k, r in enumerate(ref_rows) if k != 2]
    info = json.loads((tmp_path / "ensemble.json").read_text())
    assert info["failed_runs"] == [{"run": 2, "seed": broken, "status": "error",
                                    "message": "RuntimeError: injected failure", "t_final": None}]
    assert info["peaks"]["R12"]["n"] == RUNS - 1


@pytest.mark.parametrize("args", [
    ["--runs", "0"],
    ["--runs", "2", "--workers", "0"],
    ["--runs", "2", "--seed", "-1"],
    ["--workers", "2"],
    ["--seed", "-1"],
    ["--runs", "2", "--report"],
    ["--runs", "2", "--peak-window", "3:2"],
    ["--runs", "2", "--peak-window=-1:2"],
    ["--runs", "2", "--peak-window", "soon"],
    ["--peak-window", "all"],
    ["--runs", "2", "--worker-timeout", "5"],
    ["--runs", "2", "--scheduler", "tcp://127.0.0.1:1", "--worker-timeout", "0"],
])
def test_bad_arguments(problem_file, tmp_path, capsys, args):
    out = tmp_path / "out"
    assert main(["simulate", str(problem_file), *args, "--out", str(out)]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith("gaussopt: ")
    assert not out.exists()  # refused before anything was made


def test_single_run_takes_the_seed(problem_file, tmp_path):
    from gaussopt.output.tables import read_csv

    assert main(["simulate", str(problem_file), "--out", str(tmp_path / "a"), "--no-plots", "--quiet"]) == 0
    assert main(["simulate", str(problem_file), "--seed", "12345", "--out", str(tmp_path / "b"),
                 "--no-plots", "--quiet"]) == 0
    a, b = read_csv(tmp_path / "a" / "trajectory.csv"), read_csv(tmp_path / "b" / "trajectory.csv")
    assert not np.array_equal(a["h"], b["h"])  # another road
    assert json.loads((tmp_path / "b" / "summary.json").read_text())["seed"] == 12345


# ---- pieces ----------------------------------------------------------------------------------


def test_band_times():
    t = red.band_times(5.0, 1e-3)
    assert len(t) <= red.BAND_POINTS and t[0] == 0.0 and t[-1] == 5.0
    assert np.array_equal(t, np.arange(0, 5001, 10) * 1e-3)  # rows of the run, exactly
    assert np.array_equal(red.band_times(0.01, 1e-3), np.arange(11) * 1e-3)


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar():
    log = io.StringIO()
    bar = TextProgress(log)
    for done in range(1, 101):
        bar(done, 100)
    lines = log.getvalue().splitlines()
    assert len(lines) == 10 and lines[-1].startswith("  100/100 runs (100 %)")
    tty = _Tty()
    bar = TextProgress(tty)
    for done in range(1, 4):
        bar(done, 3)
    text = tty.getvalue()
    assert text.count("\r") == 3 and text.endswith("\n") and "3/3 runs" in text


@pytest.mark.slow
def test_bench_script_smoke(problem_file, tmp_path, capsys):
    """scripts/bench_ensemble.py --quick on the short problem: it runs, prints its table
    and finds the same numbers with 1 and 2 workers (no speed is asserted)."""
    script = Path(__file__).resolve().parent.parent / "scripts" / "bench_ensemble.py"
    spec = importlib.util.spec_from_file_location("bench_ensemble", script)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out_json = tmp_path / "bench.json"
    assert bench.main(["--quick", "--problem", str(problem_file), "--quiet", "--json", str(out_json)]) == 0
    text = capsys.readouterr().out
    assert "| workers |" in text and "same numbers with every worker count: yes" in text
    data = json.loads(out_json.read_text())
    assert [r["workers"] for r in data["rows"]] == [1, 2] and all(r["steps_per_s"] > 0 for r in data["rows"])
    assert data["per_run_cpu_s"]["whole run"] > 0 and data["stepping_floor_steps_per_s"] > 0


# ---- what a run sends back ---------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("name", ["rough_road", "manoeuvres_rough", "slip_turn", "moving_payload"])
def test_row_reactions_are_those_of_the_full_report(name):
    """The ensemble's row reactions against the columns of reactions.csv: the same formulas
    on the same row vectors, to 1e-12 of each quantity's scale (rounding level where it is
    zero).
    Rough roads (bumps, ISO 8608), wheel slip (a sliding lateral contact: F_lat is the
    Coulomb force) and a moving payload (more multipliers)."""
    from gaussopt.simulation.reactions import ensemble_columns, reaction_columns

    problem = load_problem(resolve_problem(name))
    sim, result = rel.simulate_realisation(problem, 3)
    mine, full = ensemble_columns(sim, result), reaction_columns(sim, result)
    for q in ("F_lat", "M12", "N1", "N2", "N_casters") + (("F_susp",) if "F_susp" in full else ()):
        assert_same_quantity(mine[q], full[q], err_msg=q)
    assert_same_quantity(mine["R12"], np.hypot(full["R12_x"], full["R12_y"]), err_msg="R12")
    if name == "slip_turn":
        assert result.slip[:, 2].any()  # the lateral contact slides somewhere


def test_suspension_force_and_loads_follow_eq_17(problem_file):
    """F_susp against eq. 17 written out from the trajectory, F = -c (z - h) - alpha (z' - h'),
    h' = (dh/ds) V, with h and its slope from the run's road (the spline of its samples);
    and the loads follow it, N1 + N2 = (N1 + N2)_static (1 + F / W) while no wheel lifts."""
    problem = load_problem(problem_file)
    from gaussopt.simulation.reactions import ensemble_columns

    sim, result = rel.simulate_realisation(problem, 9)
    rows = ensemble_columns(sim, result)
    c = result.columns()
    rob = sim.robot
    slope = sim.road.slope(c["s"])
    F = -rob.suspension_stiffness * (c["z"] - c["h"]) - rob.suspension_damping * (c["zdot"] - slope * c["V"])
    scale = np.abs(F).max()
    assert scale > 100.0  # the bumps push: hundreds of newtons
    np.testing.assert_allclose(rows["F_susp"], F, rtol=0, atol=1e-9 * scale)
    n1, n2, _ = rob.static_loads()
    W = sum(rob.static_loads())
    up = (rows["N1"] > 0) & (rows["N2"] > 0)
    np.testing.assert_allclose((rows["N1"] + rows["N2"])[up], ((n1 + n2) * (1 + F / W))[up], rtol=1e-12)


@pytest.mark.slow
def test_peaks_are_taken_where_the_road_starts(problem_file, tmp_path):
    """Run k's peaks against the single run of its seed (``simulate --seed``, its
    reactions.csv and trajectory.csv): by default the maxima from the last row before the
    road first rises, and with --peak-window T0:T1 those over [T0, T1]."""
    from gaussopt.output.tables import read_csv

    k = 3
    seed = jobs.realisation_seed(SEED, k)
    single = tmp_path / "single"
    assert main(["simulate", str(problem_file), "--seed", str(seed), "--out", str(single), "--no-plots",
                 "--quiet"]) == 0
    traj, reac = read_csv(single / "trajectory.csv"), read_csv(single / "reactions.csv")
    R12 = np.hypot(reac["R12_x"], reac["R12_y"])
    first = int(np.flatnonzero(np.abs(traj["h"] - traj["h"][0]) > 1e-6)[0]) - 1  # a micrometre up
    for window, a, b in ((None, first, len(traj["t"])), ("0.4:0.7", 400, 701), ("all", 0, len(traj["t"]))):
        out = tmp_path / f"ens{window}"
        extra = [] if window is None else ["--peak-window", window]
        assert main(["simulate", str(problem_file), "--runs", str(k + 1), "--seed", str(SEED), "--workers", "1",
                     "--out", str(out), "--no-plots", "--quiet", *extra]) == 0
        header, rows = runs_table(out / "runs.csv")
        row = dict(zip(header, rows[k]))
        assert float(row["peak_from_s"]) == traj["t"][a] and float(row["peak_to_s"]) == traj["t"][b - 1]
        assert float(row["R12_peak"]) == R12[a:b].max()
        assert float(row["N1_peak"]) == reac["N1"][a:b].max() and float(row["N1_min"]) == reac["N1"][a:b].min()
        assert float(row["z_peak"]) == np.abs(traj["z"][a:b]).max()
        assert float(row["i1_peak"]) == np.abs(traj["i1"][a:b]).max()
    assert 0.0 < traj["t"][first] < 0.5  # the first bump (at s = 0.05 m) comes after the start transient
    assert R12[first:].max() < R12.max()  # the start transient, which the default window leaves out


def test_an_ensemble_with_no_road_is_reduced_too(tmp_path):
    """A payload-only ensemble (load_jump: a flat road, a 30 kg load at t = 2 s), which
    failed every run with KeyError 'z': its runs succeed, the peaks are those of the single
    run's tables from the load's time on, and z, F_susp are 0 (nothing moves the body)."""
    from gaussopt.output.tables import read_csv

    out, single = tmp_path / "ens", tmp_path / "single"
    assert main(["simulate", "load_jump", "--runs", "2", "--seed", "0", "--workers", "1", "--out", str(out),
                 "--no-plots", "--quiet"]) == 0
    header, rows = runs_table(out / "runs.csv")
    row = dict(zip(header, rows[1]))
    assert row["success"] == "1" and float(row["peak_from_s"]) == 2.0
    assert main(["simulate", "load_jump", "--seed", row["seed"], "--out", str(single), "--no-plots", "--quiet"]) == 0
    traj, reac = read_csv(single / "trajectory.csv"), read_csv(single / "reactions.csv")
    a = int(np.flatnonzero(traj["t"] >= 2.0 - 1e-12)[0])
    assert float(row["N1_peak"]) == reac["N1"][a:].max() and float(row["N1_min"]) == reac["N1"][a:].min()
    assert float(row["R12_peak"]) == np.hypot(reac["R12_x"], reac["R12_y"])[a:].max()
    assert float(row["i2_peak"]) == np.abs(traj["i2"][a:]).max()
    assert float(row["z_peak"]) == 0.0 and float(row["F_susp_peak"]) == 0.0


@pytest.mark.parametrize("case", ["file", "under_file", "proc"])
def test_bad_out_is_refused_before_the_work(problem_file, tmp_path, capsys, monkeypatch, case):
    """A bad --out: one line naming it, exit 2, and not one run started."""
    def no_work(*args, **kwargs):
        raise AssertionError("the ensemble ran before the output folder was checked")

    monkeypatch.setattr(ens, "run_ensemble", no_work)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    out = {"file": blocker, "under_file": blocker / "sub", "proc": Path("/proc/gaussopt-ensemble")}[case]
    assert main(["simulate", str(problem_file), "--runs", "2", "--out", str(out)]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and str(out) in err[0]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["rough_road", "stick_breakaway", "slip_turn", "load_jump"])
def test_compiled_event_path_gives_the_same_numbers(name):
    """The ensemble's simulators evaluate the event path (stick, breakaway, slip, a load
    landing) compiled; a run must be the run of the virtual machine, with the same events,
    to 1e-12 of each quantity's scale."""
    from gaussopt.simulation.simulator import make_simulator

    problem = load_problem(resolve_problem(name))
    sim_vm, change = make_simulator(problem, 2)
    sim_c, _ = rel.make_realisation(problem, 2)
    args = (problem.initial, problem.voltages, min(problem.simulation.duration, 3.0), problem.simulation.dt)
    a, b = sim_vm.run(*args, load_change=change), sim_c.run(*args, load_change=change)
    assert a.success and len(a.events) > 0  # the event path was taken
    assert [(e.t, e.kind, e.element) for e in a.events] == [(e.t, e.kind, e.element) for e in b.events]
    np.testing.assert_array_equal(a.t, b.t)  # the same grid of rows
    for k in ("x", "xr", "energy", "U"):
        assert_same_quantity(getattr(a, k), getattr(b, k), err_msg=k)


# ---- scale ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("window", [rel.PeakWindow(), rel.PeakWindow(0.3, 0.7)])
def test_a_run_reduced_in_blocks_is_the_run_reduced_whole(problem_file, monkeypatch, window):
    """A run hands its rows over in blocks (memory flat in its length); blocks of 97 rows
    (grid instants, the bumps and the window's ends fall on and across their edges) give
    the outcome of one block, bit for bit."""
    pf = rel.ProblemFile.read(problem_file)
    t_band = red.band_times(1.0, 1e-3)
    outcomes = {}
    for rows in (97, 10**6):
        monkeypatch.setattr(rel, "BLOCK_ROWS", rows)
        outcomes[rows] = [rel.run_realisation(rel.RunJob(pf, k, jobs.realisation_seed(SEED, k), t_band, window))
                          for k in range(2)]
    for a, b in zip(outcomes[97], outcomes[10**6]):
        assert a.success and (a.peaks, a.least, a.final) == (b.peaks, b.least, b.final)
        assert (a.peak_from, a.peak_to, a.t_final) == (b.peak_from, b.peak_to, b.t_final)
        for q in rel.BAND_QUANTITIES:
            np.testing.assert_array_equal(a.bands[q], b.bands[q], err_msg=q)
        assert np.isfinite(a.bands["N1"]).all()


def test_blocks_handed_over_as_views_reduce_as_copies_do(problem_file, monkeypatch):
    """A run without spectra hands its blocks to the reducer as views of the run's buffers
    (reused for the next block); in blocks of 97 rows the outcome is that of copied blocks,
    bit for bit."""
    pf = rel.ProblemFile.read(problem_file)
    t_band = red.band_times(1.0, 1e-3)
    monkeypatch.setattr(rel, "BLOCK_ROWS", 97)
    views = [rel.run_realisation(rel.RunJob(pf, k, jobs.realisation_seed(SEED, k), t_band)) for k in range(2)]
    rows = rel.run_realisation_rows
    monkeypatch.setattr(rel, "run_realisation_rows", lambda *a, **kw: rows(*a, **{**kw, "block_views": False}))
    copies = [rel.run_realisation(rel.RunJob(pf, k, jobs.realisation_seed(SEED, k), t_band)) for k in range(2)]
    for a, b in zip(views, copies):
        assert a.success and (a.peaks, a.least, a.final) == (b.peaks, b.least, b.final)
        assert (a.peak_from, a.peak_to, a.t_final, a.start) == (b.peak_from, b.peak_to, b.t_final, b.start)
        for q in rel.BAND_QUANTITIES:
            np.testing.assert_array_equal(a.bands[q], b.bands[q], err_msg=q)


def test_the_reduced_row_reactions_are_the_full_ones(problem_file):
    """The row reactions the reduction asks for (each alone, and the reduction's set) are
    those of all of them, bit for bit, and those of reactions.csv to 1e-12 of each scale;
    a name that is not an ensemble column is refused."""
    from gaussopt.simulation.reactions import ENSEMBLE_COLUMNS, ensemble_columns, reaction_columns

    sim, result = rel.simulate_realisation(load_problem(problem_file), 3)
    whole, full = ensemble_columns(sim, result), reaction_columns(sim, result)
    assert set(rel.REDUCED_COLUMNS) == {"F_lat", "R12", "M12", "N1", "N2", "F_susp"}
    for names in [(q,) for q in ENSEMBLE_COLUMNS] + [rel.REDUCED_COLUMNS]:
        got = ensemble_columns(sim, result, names)
        assert list(got) == list(names)
        for q in names:
            np.testing.assert_array_equal(got[q], whole[q], err_msg=q)
            want = np.hypot(full["R12_x"], full["R12_y"]) if q == "R12" else full[q]
            assert_same_quantity(got[q], want, err_msg=q)
    with pytest.raises(KeyError):
        ensemble_columns(sim, result, ("F_lat", "Z"))


def test_an_ensemble_that_cannot_fit_in_memory_is_refused(problem_file, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["simulate", str(problem_file), "--runs", str(10**12), "--out", str(out)]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "--runs 1000000000000" in err[0] and "at most" in err[0]
    assert not out.exists()


@pytest.mark.slow
def test_memory_stays_flat_however_long_the_runs(problem_file, tmp_path):
    """Peak memory of a process making one run of 10 s and one of 1000 s (100 times the
    rows): the rows go through in blocks, so the long run needs hardly more."""
    code = (
        "import resource, sys\n"
        "from gaussopt.simulation import ensemble as ens\n"
        "r = ens.run_ensemble(sys.argv[1], 1, workers=1)\n"
        "assert r.success, r.runs[0].message\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
    )
    peaks = {}
    for duration in (10.0, 1000.0):
        data = yaml.safe_load(problem_file.read_text())
        data["simulation"]["duration"] = duration
        path = tmp_path / f"long{int(duration)}.yaml"
        path.write_text(yaml.safe_dump(data))
        proc = subprocess.run([sys.executable, "-c", code, str(path)], env=subprocess_env(), capture_output=True,
                              text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr
        peaks[duration] = int(proc.stdout.split()[-1]) * 1024
    # all rows of the long run at once would be 1e6 x ~70 doubles, some 800 MB with the
    # reactions (the code before the blocks peaked at 1.6 GB for 2000 s)
    assert peaks[1000.0] < peaks[10.0] + 100e6, peaks
