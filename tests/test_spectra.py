"""Load spectra of the reactions (gaussopt.fatigue, ``gaussopt spectra``): streamed
rainflow counting equals counting the whole series, damage-equivalent loads against an
independent four-point count, a sine's known DEL, exact scaling, the bins, Welch, the
``spectra`` section's checks, the command on a run's folder, and bounded memory on a
1-hour series.
"""

from __future__ import annotations

import json
import math
import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rainflow
import yaml
from scipy import signal

import gaussopt
from gaussopt.cli import main
from gaussopt.fatigue import (
    DamageSum, LoadSpectra, PooledSpectra, RainflowCounter, RangeMeanHistogram, ReversalStream, RoadProfile,
    WelchStream, count_cycles, del_distribution, iso8608_band, iso8608_psd, run_columns,
)
from gaussopt.fatigue.counting import Cycles
from gaussopt.output.tables import read_table
from gaussopt.problem import ProblemError, default_problem_path, load_problem
from gaussopt.problem.specs import ISO8608_GD0, SpectraSpec

DEL_REL_TOL = 1e-9
"""Bound between the DELs and an independent count on the same rows (the contract's)."""
STREAM_REL_TOL = 1e-12
"""Streamed against whole-series sums: the same terms added in other groupings."""
ROUNDING_GATE_N = 1e-12 * 63.0 * 9.81
"""The hysteresis gate of the rough-road robot's reactions [N] (1e-12 of its weight)."""
REACTIONS = ("R12", "M12", "F_lat", "N1", "N2", "N_casters", "F_trac1", "F_trac2")


# ---- an independent count: ASTM E1049-85's four-point method, coded here ---------------


def turning_points(x: np.ndarray) -> list[float]:
    """Peaks and valleys of x with the ends (repeated values merged)."""
    y = [float(v) for k, v in enumerate(x) if k == 0 or v != x[k - 1]]
    if len(x) >= 2 and len(y) == 1:
        return [y[0], y[0]]
    out = y[:1]
    for k in range(1, len(y) - 1):
        if (y[k] - y[k - 1]) * (y[k + 1] - y[k]) < 0:
            out.append(y[k])
    return out + y[-1:] if len(y) > 1 else out


def four_point(x: np.ndarray) -> list[tuple[float, float]]:
    """(range, count) of the four-point method: of four successive points A B C D, the
    inner range |B - C| is a full cycle when it lies within both outer ranges; the points
    never closed (the residue) give half cycles, pair by pair."""
    stack: list[float] = []
    out: list[tuple[float, float]] = []
    for p in turning_points(x):
        stack.append(p)
        while len(stack) >= 4:
            a, b, c, d = stack[-4:]
            inner = abs(b - c)
            if inner <= abs(a - b) and inner <= abs(c - d):
                out.append((inner, 1.0))
                del stack[-3:-1]
            else:
                break
    out += [(abs(stack[k + 1] - stack[k]), 0.5) for k in range(len(stack) - 1)]
    return out


def independent_del(x: np.ndarray, m: float, n_ref: float) -> float:
    return (math.fsum(n * s**m for s, n in four_point(x)) / n_ref) ** (1.0 / m)


def series(kind: int, n: int, rng: np.random.Generator) -> np.ndarray:
    if kind == 0:
        return rng.normal(size=n)
    if kind == 1:
        return np.round(2.0 * rng.normal(size=n))  # repeated values, plateaus
    if kind == 2:
        return np.cumsum(rng.normal(size=n))
    return np.repeat(rng.integers(0, 3, size=n), rng.integers(1, 4, size=n)).astype(float)[:n]


def streamed(x: np.ndarray, sizes, defer: int | None = None) -> Cycles:
    rc, parts, i = (RainflowCounter() if defer is None else RainflowCounter(defer)), [], 0
    for k in sizes:
        if i >= x.size:
            break
        parts.append(rc.feed(x[i:i + k]))
        i += k
    if i < x.size:
        parts.append(rc.feed(x[i:]))
    parts.append(rc.finish())
    return Cycles(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("range", "mean", "count")))


# ---- counting --------------------------------------------------------------------------


@pytest.mark.parametrize("defer", [0, 1, 7, None])
def test_streaming_equals_whole_series_exactly(defer):
    """Fed in blocks of 1 ... 40 samples, the counter gives exactly the cycles (range,
    mean, count, in order) of rainflow.extract_cycles on the whole series, whether it
    counts each block's reversals at once (defer 0, 1), a few blocks' or (the default)
    all of them at the end."""
    rng = np.random.default_rng(20)
    for trial in range(600):
        x = series(trial % 4, int(rng.integers(0, 400)), rng)
        whole = count_cycles(x)
        got = streamed(x, rng.integers(1, 41, size=x.size + 1), defer)
        for f in ("range", "mean", "count"):
            assert np.array_equal(getattr(got, f), getattr(whole, f)), (trial, f)


def test_half_cycles_count_one_half():
    """The counts are 1.0 (full) or 0.5 (half), as the package gives them; a series
    with one excursion is two half cycles."""
    c = count_cycles(np.array([0.0, 1.0, 0.0]))
    assert c.count.tolist() == [0.5, 0.5] and c.range.tolist() == [1.0, 1.0]
    c = count_cycles(np.array([0.0, 4.0, 1.0, 3.0, 0.0]))
    assert sorted(zip(c.range.tolist(), c.count.tolist())) == [(2.0, 1.0), (4.0, 0.5), (4.0, 0.5)]


def test_reversals_match_the_package():
    rng = np.random.default_rng(3)
    for trial in range(300):
        x = series(trial % 4, int(rng.integers(0, 200)), rng)
        rs, got, i = ReversalStream(), [], 0
        while i < x.size:
            k = int(rng.integers(1, 17))
            got += rs.feed(x[i:i + k]).tolist()
            i += k
        got += rs.finish().tolist()
        assert got == [v for _, v in rainflow.reversals(x.tolist())], trial


def test_the_residue_stays_small():
    """The counter keeps only the open points between blocks: a random walk of 200,000
    samples leaves a residue of tens of points, not a share of the series."""
    x = np.cumsum(np.random.default_rng(5).normal(size=200_000))
    rc, most = RainflowCounter(), 0
    for i in range(0, x.size, 4096):
        rc.feed(x[i:i + 4096])
        most = max(most, len(rc.residue))
        assert len(rc.waiting) < rc.defer
    assert most < 200, most


# ---- damage-equivalent loads -------------------------------------------------------------


def test_del_of_a_sine_of_known_amplitude():
    """K periods of A cos: 2K half cycles of range 2A, so DEL = 2A (K / N_ref)^(1/M)."""
    amp, periods, q = 3.5, 40, 25
    x = amp * np.cos(np.pi * np.arange(2 * periods * q + 1) / q)
    assert x[0] == amp and x[q] == -amp
    for m in (3.0, 5.0, 10.0, 3.5):
        d = DamageSum(m)
        d.add(count_cycles(x))
        assert d.equivalent(1e6) == pytest.approx(2 * amp * (periods / 1e6) ** (1 / m), rel=1e-13)


def test_del_against_an_independent_count_on_random_series():
    rng = np.random.default_rng(11)
    for trial in range(40):
        x = series(trial % 3, 2000, rng) * 10.0 ** rng.uniform(-3, 3)
        acc = LoadSpectra(SpectraSpec(reactions=("F_lat",), bins=16), ("F_lat",))
        t = np.arange(x.size) * 1e-3
        for i in range(0, x.size, 333):
            acc.feed({"t": t[i:i + 333], "F_lat": x[i:i + 333]})
        res = acc.finish()
        for m in (3.0, 5.0, 10.0):
            want = independent_del(x, m, 1e6)
            assert res.del_["F_lat"][f"{m:g}"] == pytest.approx(want, rel=DEL_REL_TOL), (trial, m)


def test_doubling_a_signal_doubles_its_del_exactly():
    rng = np.random.default_rng(2)
    for trial in range(30):
        x = series(trial % 3, 1500, rng)
        for m in (3.0, 5.0, 10.0, 2.7):
            one, two = DamageSum(m), DamageSum(m)
            one.add(streamed(x, [97] * 20))
            two.add(streamed(2.0 * x, [97] * 20))
            assert two.equivalent(1e6) == 2.0 * one.equivalent(1e6)


def test_streamed_del_equals_the_whole_series():
    x = np.cumsum(np.random.default_rng(8).normal(size=20_000))
    for m in (3.0, 10.0):
        a, b = DamageSum(m), DamageSum(m)
        a.add(count_cycles(x))
        b.add(streamed(x, [1000] * 30))
        assert b.equivalent(1.0) == pytest.approx(a.equivalent(1.0), rel=STREAM_REL_TOL)


def test_a_constant_signal_has_no_damage():
    acc = LoadSpectra(SpectraSpec(reactions=("N1",)), ("N1",))
    acc.feed({"t": np.arange(100) * 1e-3, "N1": np.full(100, 235.44)})
    res = acc.finish()
    assert res.del_["N1"] == {"3": 0.0, "5": 0.0, "10": 0.0}


def test_reference_distance():
    """With reference_distance D, N_ref = distance / D."""
    x = np.cumsum(np.random.default_rng(4).normal(size=3000))
    spec = SpectraSpec(reactions=("N2",), reference_cycles=None, reference_distance=0.5)
    acc = LoadSpectra(spec, ("N2",))
    acc.feed({"t": np.arange(x.size) * 1e-3, "N2": x})
    res = acc.finish(distance=2.0)
    assert res.reference_cycles == 4.0
    assert res.del_["N2"]["3"] == pytest.approx(independent_del(x, 3.0, 4.0), rel=DEL_REL_TOL)


# ---- bins ------------------------------------------------------------------------------


def test_doubling_bins_equal_binning_at_the_final_width():
    """However the width grew, the cells are exactly the counts of floor(S / w),
    floor(mean / w) at the final width w, and the spectrum holds every cycle."""
    rng = np.random.default_rng(9)
    for trial in range(30):
        x = series(2, 3000, rng) * np.linspace(0.01, 1.0, 3000) ** 2  # ranges grow along the series
        bins = int(rng.integers(2, 80))
        h = RangeMeanHistogram(bins)
        rc = RainflowCounter()
        for i in range(0, x.size, 128):
            h.add(rc.feed(x[i:i + 128]))
        h.add(rc.finish())
        whole = count_cycles(x)
        w = h.width
        assert w == 2.0 ** round(math.log2(w))
        assert np.max(whole.range) < bins * w
        want: dict[tuple[int, int], int] = {}
        for r, m, c in zip(whole.range, whole.mean, whole.count):
            key = (math.floor(r / w), math.floor(m / w))
            want[key] = want.get(key, 0) + int(2 * c)
        assert h.cells == want, trial
        half = w / 2  # the smallest width that holds them: half of it does not
        means = [math.floor(m / half) for m in whole.mean]
        assert np.max(whole.range) >= bins * half or max(means) - min(means) >= bins
        lo, hi, cycles = h.spectrum()
        assert lo.size == bins and np.all(hi - lo == w) and cycles.sum() == whole.count.sum()


def _binned(cycles: Cycles, w: float) -> dict[tuple[int, int], int]:
    out: dict[tuple[int, int], int] = {}
    for r, m, c in zip(cycles.range, cycles.mean, cycles.count):
        key = (math.floor(r / w), math.floor(m / w))
        out[key] = out.get(key, 0) + int(2 * c)
    return out


def test_pooled_runs_equal_all_their_cycles_binned_at_once():
    """An ensemble's pooled spectrum holds every run's cycles binned at the final width,
    its DEL is (sum of the runs' damage / sum of their N_ref)^(1/M), and the runs' DELs
    go to runs.csv columns and a distribution with a confidence interval of the mean."""
    rng = np.random.default_rng(12)
    spec = SpectraSpec(reactions=("F_trac1",), bins=24)
    pool, runs, cycles = PooledSpectra(), [], []
    for k in range(7):
        x = series(2, 1500, rng) * (k + 1) ** 2
        acc = LoadSpectra(spec, ("F_trac1",), psd=k % 2 == 0)  # the counts need no PSD
        acc.feed({"t": np.arange(x.size) * 1e-3, "F_trac1": x})
        runs.append(acc.finish())
        cycles.append(count_cycles(x))
        pool.add(runs[-1])
    pooled = pool.result()
    h = pooled.spectra["F_trac1"].histogram
    every = Cycles(*(np.concatenate([getattr(c, f) for c in cycles]) for f in ("range", "mean", "count")))
    assert h.cells == _binned(every, h.width) and np.max(every.range) < 24 * h.width
    for m in (3.0, 5.0, 10.0):
        want = (math.fsum(float(np.sum(c.count * c.range**m)) for c in cycles) / 7e6) ** (1 / m)
        assert pooled.del_["F_trac1"][f"{m:g}"] == pytest.approx(want, rel=1e-12)
    assert pooled.reference_cycles == 7e6 and pooled.rows == 7 * 1500
    assert sorted(run_columns(runs[0])) == ["del_F_trac1_m10", "del_F_trac1_m3", "del_F_trac1_m5"]
    values = [r.del_["F_trac1"]["3"] for r in runs]
    d = pool.distribution()["F_trac1"]["3"]
    assert d == del_distribution(values) and d["n"] == 7
    assert d["ci_low"] < d["mean"] < d["ci_high"] and d["p5"] <= d["p50"] <= d["p95"]
    half = signal_t_half(values)
    assert d["ci_high"] - d["mean"] == pytest.approx(half, rel=1e-12)


def signal_t_half(values) -> float:
    """Half the 95 % interval of the mean, t(0.975, n - 1) s / sqrt(n)."""
    from scipy import stats

    v = np.asarray(values)
    return stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size)


# ---- PSD -------------------------------------------------------------------------------


def test_welch_streamed_equals_scipy_on_the_whole_series():
    x = np.random.default_rng(6).normal(size=10_000)
    w = WelchStream(1000.0, 512)
    for i in range(0, x.size, 777):
        w.feed(x[i:i + 777])
    f, p = w.result()
    f0, p0 = signal.welch(x, fs=1000.0, nperseg=512)
    assert np.array_equal(f, f0)
    assert np.max(np.abs(p - p0)) <= STREAM_REL_TOL * np.max(p0)
    both = WelchStream(1000.0, 512)  # several series at once: a row each
    for i in range(0, x.size, 777):
        both.feed(np.stack([x[i:i + 777], 3.0 * x[i:i + 777]]))
    f2, p2 = both.result()
    assert np.array_equal(f2, f0) and p2.shape == (2, f0.size)
    assert np.max(np.abs(p2[0] - p0)) <= STREAM_REL_TOL * np.max(p0)
    assert np.max(np.abs(p2[1] - 9.0 * p0)) <= 9.0 * STREAM_REL_TOL * np.max(p0)


def test_iso8608_band_and_a_drawn_profile():
    """The band is Gd(n0) (n/n0)^-2 / 2 ... x 2 with the problem layer's constants; a
    profile drawn with class C's PSD has its Welch PSD in the band."""
    n = np.array([0.05, 0.1, 1.0])
    lo, hi = iso8608_band("C", n)
    assert iso8608_psd("C", 0.1) == ISO8608_GD0["C"]
    assert np.allclose(hi / lo, 4.0) and np.allclose(iso8608_psd("C", n) * n**2, ISO8608_GD0["C"] * 0.01)
    rng = np.random.default_rng(1)
    ds, length = 0.05, 2000.0
    size = int(round(length / ds))
    nk = np.arange(size // 2 + 1) / length
    keep = (nk >= 1 / 90) & (nk <= 1 / 0.35)
    amp = np.zeros(nk.size)
    amp[keep] = np.sqrt(2.0 * iso8608_psd("C", nk[keep]) / length)  # a_k of sum a_k cos(2 pi n_k s + phi_k)
    h = np.fft.irfft(size * amp / 2 * np.exp(2j * np.pi * rng.uniform(size=nk.size)), n=size)
    s = np.arange(size) * ds
    prof = RoadProfile(ds, nperseg=1024)
    for i in range(0, s.size, 1000):
        prof.feed(s[i:i + 1000], h[i:i + 1000])
    f, p = prof.result()
    band = (f > 0.1) & (f < 2.0)
    lo, hi = iso8608_band("C", f[band])
    inside = np.mean((p[band] > lo) & (p[band] < hi))
    assert inside > 0.9, inside


# ---- the spectra section -----------------------------------------------------------------


def _problem_with(tmp_path: Path, spectra) -> Path:
    data = yaml.safe_load(default_problem_path().read_text(encoding="utf-8"))
    data["spectra"] = spectra
    p = tmp_path / "case.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return p


@pytest.mark.parametrize("spectra, key, fragment", [
    ({"reactions": []}, "spectra.reactions", "non-empty list"),
    ({"reactions": ["R12", "F_axle"]}, "spectra.reactions[1]", "a reaction"),
    ({"reactions": ["R12", "R12"]}, "spectra.reactions[1]", "not named before"),
    ({"wohler_exponents": []}, "spectra.wohler_exponents", "non-empty list"),
    ({"wohler_exponents": [3, 0]}, "spectra.wohler_exponents[1]", "positive"),
    ({"wohler_exponents": [-5]}, "spectra.wohler_exponents[0]", "positive"),
    ({"reference_cycles": 0}, "spectra.reference_cycles", "positive"),
    ({"reference_cycles": 1e6, "reference_distance": 10.0}, "spectra.reference_distance", "not both"),
    ({"bins": 0}, "spectra.bins", "range bins"),
    ({"bins": 1}, "spectra.bins", "range bins"),
    ({"bins": 2.5}, "spectra.bins", "range bins"),
    ({"from": -1.0}, "spectra.from", "non-negative"),
    ({"from": 99.0}, "spectra.from", "before the end of the run"),
    ({"colour": "red"}, "spectra.colour", "unknown key"),
    ([1, 2], "spectra", "a mapping"),
])
def test_bad_settings_are_refused_in_one_line(tmp_path, spectra, key, fragment):
    path = _problem_with(tmp_path, spectra)
    with pytest.raises(ProblemError) as info:
        load_problem(path)
    msg = str(info.value)
    assert len(msg.splitlines()) == 1 and str(path) in msg and f"{key}:" in msg and fragment in msg, msg


def test_the_section_defaults(tmp_path):
    spec = load_problem(_problem_with(tmp_path, {})).spectra
    assert spec == SpectraSpec()
    assert spec.reactions_for(road=True) == ("R12", "M12", "F_lat", "N1", "N2", "F_susp", "N_casters")
    assert spec.reactions_for(road=False, available=()) == ("R12", "M12", "F_lat", "N1", "N2")
    spec = load_problem(_problem_with(tmp_path, {"reactions": ["F_trac1"], "wohler_exponents": [4],
                                                 "reference_distance": 100, "bins": 8, "from": 1})).spectra
    assert spec == SpectraSpec(("F_trac1",), (4.0,), None, 100.0, 8, 1.0)


# ---- gaussopt spectra FOLDER -------------------------------------------------------------


@pytest.fixture(scope="module")
def road_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("spectra") / "rough_road"
    assert main(["simulate", "rough_road", "--out", str(out), "--quiet", "--no-plots"]) == 0
    return out


def test_cli_dels_against_an_independent_count_on_the_runs_reactions(road_run, tmp_path):
    out = tmp_path / "spectra"
    code = main(["spectra", str(road_run), "--reactions", ",".join(REACTIONS), "--from", "0.5",
                 "--bins", "32", "--out", str(out), "--quiet"])
    assert code == 0
    doc = json.loads((out / "spectra.json").read_text(encoding="utf-8"))["spectra"]
    rows = read_table(road_run, "reactions")
    keep = rows["t"] >= 0.5
    for r in REACTIONS:
        x = np.hypot(rows["R12_x"], rows["R12_y"])[keep] if r == "R12" else rows[r][keep]
        for m in ("3", "5", "10"):
            want = independent_del(x, float(m), 1e6)
            got = doc["del"][r][m]
            # rounding-level reactions (F_lat, M12 on a straight road) are gated at 1e-12 of the weight
            assert got == pytest.approx(want, rel=DEL_REL_TOL, abs=ROUNDING_GATE_N), (r, m)
    assert doc["settings"]["from"] == 0.5 and doc["rows"] == int(np.sum(keep))
    header = (out / "spectra.csv").read_text(encoding="utf-8").splitlines()
    assert header[0] == "reaction,range_low,range_high,cycles" and len(header) == 1 + 32 * len(REACTIONS)
    assert (out / "range_mean.csv").read_text().startswith("reaction,range_low,range_high,mean_low,mean_high,cycles\n")
    assert (out / "psd.csv").read_text().startswith("reaction,frequency,psd\n")
    psd = [line.split(",") for line in (out / "psd.csv").read_text().splitlines()[1:]]
    f0, p0 = signal.welch(rows["N1"][keep], fs=1000.0, nperseg=1024)
    got = np.array([[float(f), float(p)] for r, f, p in psd if r == "N1"])
    assert np.allclose(got[:, 0], f0, rtol=1e-12, atol=0)
    assert np.max(np.abs(got[:, 1] - p0)) <= STREAM_REL_TOL * np.max(p0)
    for name in ("spectra_exceedance.png", "spectra_psd.png", "road_psd.png", "road_psd.csv"):
        assert (out / name).is_file(), name


def test_cli_writes_into_the_folder_and_keeps_gaussopts_files(road_run, tmp_path):
    folder = tmp_path / "run"
    shutil.copytree(road_run, folder)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    assert main(["spectra", str(folder), "--reactions", "N1,N2", "--quiet"]) == 0
    after = {p.name: p.read_bytes() for p in folder.iterdir()}
    assert all(after[name] == data for name, data in before.items())
    assert {"spectra.csv", "range_mean.csv", "psd.csv", "spectra.json"} <= set(after)


def test_cli_missing_columns_exit_2_in_one_line(road_run, tmp_path, capsys):
    """A road run's default reactions include F_susp: a table without it is refused."""
    from gaussopt.output.tables import write_csv

    folder = tmp_path / "cut"
    shutil.copytree(road_run, folder)
    rows = read_table(folder, "reactions")
    write_csv(folder / "reactions.csv", {k: v for k, v in rows.items() if k != "F_susp"})
    assert main(["spectra", str(folder), "--out", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "missing columns F_susp" in err, err


@pytest.mark.parametrize("flags, fragment", [
    (["--bins", "0"], "--bins: expected"),
    (["--bins", "1"], "--bins: expected"),
    (["--reactions", "R12,Foo"], "--reactions[1]: expected a reaction"),
    (["--wohler-exponents", "3,-1"], "--wohler-exponents[1]: expected a positive number"),
    (["--wohler-exponents", "three"], "--wohler-exponents: expected comma-separated numbers"),
    (["--from", "100"], "--from: expected a start time before the end of the run"),
    (["--reference-cycles", "1", "--reference-distance", "2"], "not both"),
])
def test_cli_bad_flags_exit_2_in_one_line(road_run, tmp_path, capsys, flags, fragment):
    code = main(["spectra", str(road_run), "--reactions", "N1", *flags, "--out", str(tmp_path / "o")]
                if "--reactions" not in flags else ["spectra", str(road_run), *flags, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and fragment in err, err


def test_cli_refuses_to_overwrite_a_file_it_did_not_write(road_run, tmp_path, capsys):
    other = tmp_path / "other"
    other.mkdir()
    (other / "spectra.csv").write_text("mine\n", encoding="utf-8")
    assert main(["spectra", str(road_run), "--reactions", "N1", "--out", str(other)]) == 2
    assert (other / "spectra.csv").read_text(encoding="utf-8") == "mine\n"
    assert "not written by gaussopt" in capsys.readouterr().err


def test_cli_reads_parquet_and_the_folder_without_summary(tmp_path):
    """Any folder with reactions.parquet: the same DELs as the CSV of the same rows."""
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    rng = np.random.default_rng(0)
    n = 5000
    cols = {"t": np.arange(n) * 1e-3, "N1": 200 + np.cumsum(rng.normal(size=n)),
            "R12_x": rng.normal(size=n), "R12_y": rng.normal(size=n)}
    for fmt in ("csv", "parquet"):
        folder = tmp_path / fmt
        folder.mkdir()
        if fmt == "parquet":
            pq.write_table(pa.table(cols), folder / "reactions.parquet")
        else:
            from gaussopt.output.tables import write_csv

            write_csv(folder / "reactions.csv", cols)
        assert main(["spectra", str(folder), "--reactions", "N1,R12", "--quiet"]) == 0
    a = json.loads((tmp_path / "csv" / "spectra.json").read_text())["spectra"]["del"]
    b = json.loads((tmp_path / "parquet" / "spectra.json").read_text())["spectra"]["del"]
    assert a == b
    assert a["N1"]["5"] == pytest.approx(independent_del(cols["N1"], 5.0, 1e6), rel=DEL_REL_TOL)


# ---- scale: a 1-hour series in bounded memory ---------------------------------------------

HOUR_ROWS = 3_600_000
"""1 hour at dt = 1 ms."""
ADDRESS_LIMIT = 3 * 2**30
"""ulimit -v of the child [bytes]: enough for the interpreter, numpy, scipy, pyarrow and
matplotlib, not for a process that would also be holding the table's columns whole."""
PEAK_RSS_LIMIT_MB = 300
"""The child's peak resident memory [MB]: its imports (numpy, scipy, pyarrow, matplotlib)
take about 170 MB, the stream measured 225 MB in all; the 4 columns it reads, whole, would
be 115 MB more as float64 alone (reading the table whole peaked at 400 MB)."""


def test_a_one_hour_series_streams_in_bounded_memory(tmp_path):
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    folder = tmp_path / "hour"
    folder.mkdir()
    t = np.arange(HOUR_ROWS) * 1e-3
    rng = np.random.default_rng(1)
    cols = {"t": t, "N1": 235.0 + 20 * np.sin(2 * np.pi * 1.3 * t) + 5 * np.sin(2 * np.pi * 7.1 * t),
            "F_susp": 30 * np.sin(2 * np.pi * 2.2 * t + 0.3) + rng.normal(scale=0.01, size=HOUR_ROWS),
            "R12_x": 40 * np.cos(2 * np.pi * 0.7 * t), "R12_y": 5 * np.sin(2 * np.pi * 3.1 * t)}
    pq.write_table(pa.table(cols), folder / "reactions.parquet", row_group_size=65536)
    del cols, t
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(Path(gaussopt.__file__).resolve().parents[1]),
                                         *filter(None, [env.get("PYTHONPATH")])])
    code = ("import sys\n"
            "from gaussopt.cli import main\n"
            "rc = main(['spectra', sys.argv[1], '--reactions', 'N1,R12', '--quiet'])\n"
            # the peak of this image (VmHWM), not ru_maxrss: that one keeps the peak of the
            # forked test process before the exec
            "print([l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM')][0])\n"
            "sys.exit(rc)\n")

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_LIMIT, ADDRESS_LIMIT))

    proc = subprocess.run([sys.executable, "-c", code, str(folder)], env=env, capture_output=True, text=True,
                          timeout=1800, preexec_fn=limit)
    assert proc.returncode == 0, proc.stderr
    peak_mb = int(proc.stdout.split()[-1]) / 1024
    assert peak_mb < PEAK_RSS_LIMIT_MB, peak_mb
    doc = json.loads((folder / "spectra.json").read_text())["spectra"]
    assert doc["rows"] == HOUR_ROWS and doc["del"]["N1"]["3"] > 0


def test_non_finite_reactions_are_refused(tmp_path, capsys):
    from gaussopt.output.tables import write_csv

    x = np.sin(np.arange(100) * 0.3)
    x[40] = np.nan
    write_csv(tmp_path / "reactions.csv", {"t": np.arange(100) * 1e-3, "N1": x})
    assert main(["spectra", str(tmp_path), "--reactions", "N1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "N1: expected finite values, got nan at t = 0.04 s" in err, err
    assert not (tmp_path / "spectra.csv").exists()


# ---- physics: stick and breakaway in the traction forces -----------------------------------


def test_a_breakaway_shows_in_the_traction_forces_spectrum(tmp_path):
    """stick_breakaway: while both wheels are stuck by rolling friction (the robot at rest)
    the traction forces stay at rounding level (no cycle above 1e-12 N); wheel k's
    breakaway (wheel 1 at 1 s, wheel 2 at 2 s) is a jump of F_trac_k that the spectrum holds
    as a range of at least that jump, and its DEL is orders of magnitude above."""
    out = tmp_path / "stick"
    assert main(["simulate", "stick_breakaway", "--out", str(out), "--quiet", "--no-plots"]) == 0
    rows = read_table(out, "reactions")
    events = json.loads((out / "summary.json").read_text())["events"]
    spec = SpectraSpec(reactions=("F_trac1", "F_trac2"))
    first = min(e["t"] for e in events if e["kind"] == "breakaway")
    for k in (1, 2):
        name = f"F_trac{k}"
        t_break = next(e["t"] for e in events if e["wheel"] == k and e["kind"] == "breakaway")
        stuck = rows["t"] < first - 1e-3
        acc = LoadSpectra(spec, (name,))
        acc.feed({"t": rows["t"][stuck], name: rows[name][stuck]})
        before = acc.finish()
        lo, hi, cycles = before.spectra[name].histogram.spectrum()
        assert hi[np.nonzero(cycles)[0].max()] < 1e-12, name
        acc = LoadSpectra(spec, (name,))
        acc.feed(rows)
        whole = acc.finish()
        after = (rows["t"] > t_break) & (rows["t"] < t_break + 0.05)
        jump = float(np.max(rows[name][after]) - rows[name][rows["t"] < t_break][-1])
        assert jump > 0.5
        lo, hi, cycles = whole.spectra[name].histogram.spectrum()
        assert hi[np.nonzero(cycles)[0].max()] >= jump and whole.del_[name]["3"] > 1e3 * before.del_[name]["3"]


# ---- exit codes: a failure while working, and signals ---------------------------------------


def test_a_failure_while_counting_exits_3(tmp_path, monkeypatch, capsys):
    from gaussopt.fatigue import loads
    from gaussopt.output.tables import write_csv

    write_csv(tmp_path / "reactions.csv", {"t": np.arange(50) * 1e-3, "N1": np.sin(np.arange(50.0))})

    def broken(self, columns):
        raise RuntimeError("counter broke")

    monkeypatch.setattr(loads.LoadSpectra, "feed", broken)
    assert main(["spectra", str(tmp_path), "--reactions", "N1"]) == 3
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "counter broke" in err
    assert not (tmp_path / "spectra.json").exists()


def _points_to(fd: Path, name: str) -> bool:
    try:
        return os.readlink(fd).endswith(name)
    except OSError:
        return False


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_a_signal_exits_130_and_leaves_no_file(tmp_path, signame):
    import signal as signals
    import time

    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    n = 3_000_000  # white noise: about 2 million reversals per reaction, many seconds of counting
    rng = np.random.default_rng(0)
    pq.write_table(pa.table({"t": np.arange(n) * 1e-3, "N1": rng.normal(size=n), "N2": rng.normal(size=n)}),
                   tmp_path / "reactions.parquet")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(Path(gaussopt.__file__).resolve().parents[1]),
                                         *filter(None, [env.get("PYTHONPATH")])])
    proc = subprocess.Popen([sys.executable, "-m", "gaussopt", "spectra", str(tmp_path), "--reactions", "N1,N2"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    fds = Path(f"/proc/{proc.pid}/fd")
    if not fds.is_dir():
        proc.kill()
        pytest.skip("needs /proc to see when the command reads its table")
    for _ in range(600):  # until it reads the table (its imports are done, its handlers set)
        if proc.poll() is not None or any(_points_to(fd, "reactions.parquet") for fd in fds.iterdir()):
            break
        time.sleep(0.1)
    time.sleep(0.5)
    proc.send_signal(getattr(signals, signame))
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["reactions.parquet"]


def test_cli_reference_distance_counts_per_distance_travelled(road_run, tmp_path):
    """--reference-distance D: N_ref = (distance travelled from --from on) / D, the
    distance the trapezoidal integral of |V| over trajectory.csv."""
    out = tmp_path / "per_metre"
    assert main(["spectra", str(road_run), "--reactions", "N1", "--reference-distance", "0.5", "--from", "1",
                 "--out", str(out), "--quiet"]) == 0
    doc = json.loads((out / "spectra.json").read_text())["spectra"]
    traj = read_table(road_run, "trajectory")
    keep = traj["t"] >= 1.0
    t, v = traj["t"][keep], np.abs(traj["V"][keep])
    distance = float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(t)))
    assert doc["distance_m"] == pytest.approx(distance, rel=1e-12)
    assert doc["reference_cycles_used"] == pytest.approx(distance / 0.5, rel=1e-12)
    rows = read_table(road_run, "reactions")
    x = rows["N1"][rows["t"] >= 1.0]
    assert doc["del"]["N1"]["3"] == pytest.approx(independent_del(x, 3.0, distance / 0.5), rel=DEL_REL_TOL)
