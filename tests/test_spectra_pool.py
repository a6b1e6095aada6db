"""Pooling an ensemble's load spectra (gaussopt.fatigue.pool): a run's counts as a worker
sends them, pooled in batches and in any order of arrival, give exactly the cells, the
damage sums and the DELs of pooling each run's counter in turn, and those of binning every
cycle at once; the pooled ensemble keeps only the runs' DELs; the processes that count no
PSD import no scipy.signal.
"""

from __future__ import annotations

import math
import pickle
import subprocess
import sys

import numpy as np
import pytest

from gaussopt.fatigue import (
    POOL_BATCH, LoadSpectra, PooledSpectra, RangeMeanHistogram, ReactionSpectrum, RunCounts, count_cycles,
)
from gaussopt.fatigue.counting import Cycles
from gaussopt.problem.specs import SpectraSpec

from helpers import subprocess_env


def _series(rng, n: int, scale: float) -> np.ndarray:
    return np.cumsum(rng.normal(size=n)) * scale + rng.normal() * 100 * scale


def _runs(rng, count: int, bins: int, reactions=("F_trac1", "N1")):
    spec = SpectraSpec(reactions=reactions, bins=bins)
    out, cycles = [], []
    for k in range(count):
        n = int(rng.integers(2, 900))
        scale = float(2.0 ** rng.integers(-12, 12))  # widths from 2^-20 to 2^15 across the runs
        cols = {"t": np.arange(n) * 1e-3, **{r: _series(rng, n, scale) for r in reactions}}
        acc = LoadSpectra(spec, reactions, psd=False)
        acc.feed(cols)
        out.append(acc.finish())
        cycles.append({r: count_cycles(cols[r]) for r in reactions})
    return spec, out, cycles


def _sequential(spec, runs):
    """Each run's counter merged in turn (:meth:`ReactionSpectrum.merge`), the way the
    pool was first written: the reference of the batched pool."""
    pooled = {r: ReactionSpectrum(r, spec.wohler_exponents, spec.bins) for r in spec.reactions}
    for run in runs:
        for r in spec.reactions:
            pooled[r].merge(run.spectra[r])
    return pooled


def _binned(cycles: Cycles, w: float) -> dict[tuple[int, int], int]:
    out: dict[tuple[int, int], int] = {}
    for r, m, c in zip(cycles.range, cycles.mean, cycles.count):
        key = (math.floor(r / w), math.floor(m / w))
        out[key] = out.get(key, 0) + int(2 * c)
    return out


@pytest.mark.parametrize("bins", [2, 3, 24, 64])
def test_batched_pool_equals_merging_each_run_and_binning_every_cycle(bins):
    rng = np.random.default_rng(bins)
    count = POOL_BATCH + 37  # one batch pooled on the way, the rest at the end
    spec, runs, cycles = _runs(rng, count, bins)
    want = _sequential(spec, runs)
    pool = PooledSpectra()
    for run in runs:
        pool.add(pickle.loads(pickle.dumps(run.counts())))  # as a worker sends it
    got = pool.result()
    n_ref = count * spec.reference_cycles
    for r in spec.reactions:
        h, w = got.spectra[r].histogram, want[r].histogram
        assert h.width == w.width and h.cells == w.cells
        every = Cycles(*(np.concatenate([getattr(c[r], f) for c in cycles]) for f in ("range", "mean", "count")))
        assert h.cells == _binned(every, h.width)  # independent: every cycle binned at once
        for d, e in zip(got.spectra[r].damage, want[r].damage):
            assert d.by_binade == e.by_binade  # the same sums, added in the same order
        assert got.del_[r] == {k: e.equivalent(n_ref) for k, e in zip(("3", "5", "10"), want[r].damage)}
        for m in (3.0, 5.0, 10.0):
            ref = (math.fsum(float(np.sum(c[r].count * c[r].range ** m)) for c in cycles) / n_ref) ** (1 / m)
            assert got.del_[r][f"{m:g}"] == pytest.approx(ref, rel=1e-12)
        assert got.spectra[r].cycles == want[r].cycles
    assert got.rows == sum(run.rows for run in runs) and got.reference_cycles == n_ref


def test_runs_offered_in_any_order_pool_as_in_run_order():
    """The parent offers the runs as they arrive; the pool adds them in index order, the
    failed ones (None) left out, so the bytes do not depend on the workers."""
    rng = np.random.default_rng(4)
    spec, runs, _ = _runs(rng, 40, 16)
    failed = {3, 17, 18}
    in_order = PooledSpectra()
    for k, run in enumerate(runs):
        if k not in failed:
            in_order.add(run)
    want = in_order.result()
    order = rng.permutation(len(runs)).tolist()
    shuffled = PooledSpectra()
    for k in order:
        shuffled.offer(k, None if k in failed else runs[k].counts())
    got = shuffled.result()
    assert shuffled.dels == in_order.dels and shuffled.runs == len(runs) - len(failed)
    for r in spec.reactions:
        assert got.spectra[r].histogram.cells == want.spectra[r].histogram.cells
        assert got.del_[r] == want.del_[r]
    # a run that never comes (an interrupted ensemble): the ones after it are still pooled
    gap = PooledSpectra()
    for k in [5, 1, 0, 7, 6, 2]:
        gap.offer(k, runs[k].counts())
    assert gap.runs == 3  # 0, 1, 2; 5, 6, 7 wait for 3 and 4
    gap.drain()
    assert gap.runs == 6
    ref = PooledSpectra()
    for k in (0, 1, 2, 5, 6, 7):
        ref.add(runs[k])
    assert gap.result().del_ == ref.result().del_


def test_a_run_of_zero_ranges_only_pools_as_before():
    """Cycles of range 0 only (no width yet) take the slow exact path."""
    spec = SpectraSpec(reactions=("N1",), bins=8)
    runs = []
    for k in range(3):
        s = ReactionSpectrum("N1", spec.wohler_exponents, spec.bins)
        s.histogram.add(Cycles(np.zeros(2), np.array([1.0, -3.0 * k]), np.array([0.5, 1.0])))
        if k == 2:
            s.histogram.add(Cycles(np.array([0.75]), np.array([2.0]), np.array([1.0])))
        runs.append(RangeMeanHistogram.from_binned(8, s.histogram.binned()))
        assert runs[-1].cells == s.histogram.cells and runs[-1].width == s.histogram.width
    seq = RangeMeanHistogram(8)
    for h in runs:
        seq.merge(h)
    batched = RangeMeanHistogram(8)
    batched.merge_binned([h.binned() for h in runs])
    assert batched.width == seq.width and batched.cells == seq.cells
    assert batched.spectrum()[2].tolist() == seq.spectrum()[2].tolist()


def test_counts_hold_no_counter_and_drop_their_bins_once_pooled():
    rng = np.random.default_rng(2)
    _, runs, _ = _runs(rng, 1, 64, reactions=("R12", "M12", "F_lat", "N1", "N2", "F_susp", "N_casters"))
    counts = runs[0].counts()
    assert isinstance(counts, RunCounts)
    sent = pickle.dumps(counts)
    assert b"RainflowCounter" in pickle.dumps(runs[0]) and b"RainflowCounter" not in sent  # no counter, no residue
    kept = counts.without_counts()
    assert kept.binned is None and kept.damage is None and kept.del_ == runs[0].del_
    with pytest.raises(ValueError, match="pooled already"):
        PooledSpectra().add(kept)


def test_a_pooled_run_keeps_its_dels_in_under_a_kilobyte():
    """What the ensemble keeps of a pooled run (PooledSpectra.kept) gives the same runs.csv
    columns, bit for bit, as the run's counts; the runs share one tuple of names; it takes
    far less memory than the counts without their bins."""
    import tracemalloc

    from gaussopt.fatigue import RunDels, run_columns

    rng = np.random.default_rng(4)
    _, runs, _ = _runs(rng, 40, 64, reactions=("R12", "M12", "F_lat", "N1", "N2", "F_susp", "N_casters"))
    pool = PooledSpectra()
    sent = [pickle.dumps(r.counts()) for r in runs]
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    slim = [pickle.loads(b).without_counts() for b in sent]
    mid = tracemalloc.get_traced_memory()[0]
    kept = [pool.kept(pickle.loads(b)) for b in sent]
    end = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    assert all(isinstance(k, RunDels) and k.columns is kept[0].columns for k in kept)
    for k, r in zip(kept, runs):
        want = run_columns(r)
        assert list(run_columns(k)) == list(want) and list(run_columns(k).values()) == list(want.values())
    assert (end - mid) < 0.3 * (mid - base) and (end - mid) / len(kept) < 1000, (end - mid, mid - base)
    del slim


def test_counting_imports_no_scipy_signal_nor_stats():
    """An ensemble's worker counts cycles without PSDs, and its parent pools them with the
    DELs' distribution: importing the stage, counting and pooling must not import
    scipy.signal, scipy.stats or scipy.special (about 1 s of CPU per worker, 0.3 s for
    scipy.special)."""
    code = ("import sys, numpy as np\n"
            "from gaussopt.fatigue import LoadSpectra, PooledSpectra\n"
            "from gaussopt.problem.specs import SpectraSpec\n"
            "spec = SpectraSpec(reactions=('N1',))\n"
            "acc = LoadSpectra(spec, ('N1',), psd=False)\n"
            "acc.feed({'t': np.arange(500) * 1e-3, 'N1': np.sin(np.arange(500) / 7.0)})\n"
            "pool = PooledSpectra(); pool.add(acc.finish()); pool.add(acc.finish()); pool.result(); pool.distribution()\n"
            "print(sorted(m for m in ('scipy.signal', 'scipy.stats', 'scipy.special') if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], env=subprocess_env(), capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("p", [0.6, 0.9, 0.975, 0.995])
def test_the_t_quantile_is_scipys(p):
    """The t quantile of the DELs' confidence interval (series below SERIES_DF degrees of
    freedom, Cornish-Fisher from there on) against scipy.special.stdtrit, to rounding."""
    from scipy.special import stdtrit

    from gaussopt.fatigue.student import SERIES_DF, t_quantile

    dfs = list(range(1, 60)) + list(range(SERIES_DF - 60, SERIES_DF + 5)) + [2 * SERIES_DF, 10**4, 10**6, 10**8]
    for df in dfs:
        want = float(stdtrit(df, p))
        assert t_quantile(p, df) == pytest.approx(want, rel=2e-13, abs=0.0), df
    assert t_quantile(0.5, 7) == 0.0 and t_quantile(0.975, 1) == pytest.approx(12.706204736174705, rel=1e-13)
    for bad in ((0.975, 0), (0.975, 2.5), (0.4, 3), (1.0, 3)):
        with pytest.raises(ValueError):
            t_quantile(*bad)


def test_the_journal_holds_the_runs_dels_in_the_columns_of_runs_csv(tmp_path):
    """runs.journal.csv, appended as the runs arrive, has the del_REACTION_mM columns of
    runs.csv, in its order, with each run's DELs."""
    import csv

    import yaml

    from gaussopt.problem import load_problem, resolve_problem
    from gaussopt.simulation.ensemble_journal import RunJournal
    from gaussopt.simulation.ensemble_result import EnsembleResult
    from gaussopt.simulation.jobs import realisation_seed
    from gaussopt.simulation.realisation import ProblemFile, RunJob, run_realisation, spectra_del_columns
    from gaussopt.simulation.reduction import band_times

    raw = yaml.safe_load(resolve_problem("rough_road").read_text(encoding="utf-8"))
    raw["simulation"]["duration"] = 1.0
    raw["spectra"] = {"reactions": ["F_susp", "R12"], "wohler_exponents": [3, 5], "from": 0.2}
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(raw), encoding="utf-8")
    names = spectra_del_columns(load_problem(path))
    assert names == ["del_F_susp_m3", "del_F_susp_m5", "del_R12_m3", "del_R12_m5"]
    pf, t = ProblemFile.read(path), band_times(1.0, 1e-3)
    outs = [run_realisation(RunJob(pf, k, realisation_seed(3, k), t)) for k in range(2)]
    journal = RunJournal(tmp_path, names)
    for o in outs:
        journal.add(o)
    journal.close(remove=False)
    rows = list(csv.DictReader((tmp_path / "runs.journal.csv").open(encoding="utf-8")))
    ens = EnsembleResult(name="p", source=str(path), seed=3, workers=1, scheduler=None, t=t, runs=outs)
    assert list(rows[0]) == list(ens.runs_columns())
    for row, o in zip(rows, outs):
        for name in names:
            r, m = name[4:].rsplit("_m", 1)
            assert float(row[name]) == pytest.approx(o.spectra.del_[r][m], rel=1e-15) and float(row[name]) > 0


def _array_add(h: RangeMeanHistogram, c: Cycles) -> None:
    """RangeMeanHistogram.add by its array path, whatever the number of cycles."""
    from gaussopt.fatigue import spectra

    keep, spectra.SMALL_BATCH = spectra.SMALL_BATCH, 0
    try:
        h.add(c)
    finally:
        spectra.SMALL_BATCH = keep


def test_few_cycles_bin_and_sum_as_the_array_path_bit_for_bit():
    """At most SMALL_BATCH cycles are binned and summed from lists; the cells, the width and
    the damage sums by binade are exactly those of the array path, flush after flush, and
    the cells are floor(S / w), floor(mean / w) of every cycle (an independent binning)."""
    from gaussopt.fatigue.spectra import SMALL_BATCH, split

    rng = np.random.default_rng(11)
    for trial in range(200):
        bins = int(rng.integers(2, 70))
        small = ReactionSpectrum("N1", (3.0, 5.0, 10.0, 3.5), bins)
        big = ReactionSpectrum("N1", (3.0, 5.0, 10.0, 3.5), bins)
        every = []
        for _ in range(int(rng.integers(1, 4))):  # a few flushes: the sums carry over
            n = int(rng.integers(1, SMALL_BATCH + 1))
            scale = float(2.0 ** rng.integers(-20, 20))
            rngs = np.abs(rng.normal(size=n)) * scale * (rng.random(n) > 0.1)  # some ranges 0
            c = Cycles(rngs, rng.normal(size=n) * scale, rng.choice([0.5, 1.0], size=n))
            every.append(c)
            small._flush_values(c.range.tolist(), c.mean.tolist(), c.count.tolist())
            _array_add(big.histogram, c)
            parts = split(c)
            for d in big.damage:
                d.add_split(*parts)
            big.cycles += float(np.sum(c.count))
        assert small.histogram.width == big.histogram.width, trial
        assert small.histogram._flat == big.histogram._flat, trial
        assert small.cycles == big.cycles
        for d, e in zip(small.damage, big.damage):
            assert d.by_binade == e.by_binade, trial  # exact, not approximate
        if small.histogram.width is not None:
            w = small.histogram.width
            want: dict[tuple[int, int], int] = {}
            for c in every:
                for r, m, k in zip(c.range.tolist(), c.mean.tolist(), c.count.tolist()):
                    key = (math.floor(r / w), math.floor(m / w))
                    want[key] = want.get(key, 0) + int(2 * k)
            assert small.histogram.cells == want == big.histogram.cells, trial


def test_the_gate_from_stacked_bounds_is_the_gate_of_one_reaction():
    """The hysteresis gate fed the stretch bounds of all the reactions at once keeps the
    same samples as computing them for the reaction alone, block after block."""
    from gaussopt.fatigue.spectra import GATE_CHUNK, chunk_bounds

    rng = np.random.default_rng(12)
    for trial in range(60):
        n = int(rng.integers(1, 6 * GATE_CHUNK))
        quiet = np.repeat(rng.normal(size=8), -(-n // 8))[:n] + 1e-15 * rng.normal(size=n)
        loud = np.cumsum(rng.normal(size=n))
        x = np.where(np.arange(n) % 300 < 150, quiet, loud) if trial % 2 else quiet
        a, b = ReactionSpectrum("N1", (3.0,), 8, gate=1e-9), ReactionSpectrum("N1", (3.0,), 8, gate=1e-9)
        for i in range(0, n, 200):
            blk = x[i:i + 200]
            lo, hi = chunk_bounds(np.stack([loud[i:i + 200], blk]))
            m = -(-blk.size // GATE_CHUNK)  # the bounds by hand: the last stretch filled with its last sample
            padded = np.concatenate([blk, np.full(m * GATE_CHUNK - blk.size, blk[-1])]).reshape(m, GATE_CHUNK)
            assert np.array_equal(lo[1], padded.min(axis=1)) and np.array_equal(hi[1], padded.max(axis=1))
            got = b._gated(blk, (lo[1], hi[1]))
            assert np.array_equal(a._gated(blk), got), trial


def test_the_spectra_keep_nothing_of_a_block():
    """A run hands the spectra views of a buffer it then overwrites: counting them gives the
    same counts as counting copies (LoadSpectra.feed keeps nothing of its columns)."""
    rng = np.random.default_rng(13)
    spec = SpectraSpec(reactions=("N1", "R12"), bins=16)
    names = ("t", "N1", "R12_x", "R12_y")
    n, k = 3000, 256
    series = {"t": np.arange(n) * 1e-3, **{c: np.cumsum(rng.normal(size=n)) for c in names[1:]}}
    views = LoadSpectra(spec, ("N1", "R12"), psd=True, gates={"N1": 1e-9, "R12": 1e-9})
    copies = LoadSpectra(spec, ("N1", "R12"), psd=True, gates={"N1": 1e-9, "R12": 1e-9})
    buffer = {c: np.empty(k) for c in names}
    for i in range(0, n, k):
        m = min(k, n - i)
        for c in names:
            buffer[c][:m] = series[c][i:i + m]
        views.feed({c: buffer[c][:m] for c in names})
        copies.feed({c: series[c][i:i + m].copy() for c in names})
        for c in names:
            buffer[c][:] = np.nan  # the buffer reused
    a, b = views.finish(), copies.finish()
    assert a.del_ == b.del_ and a.tables()["range_mean.csv"]["cycles"].tolist() == b.tables()["range_mean.csv"]["cycles"].tolist()
    assert all(np.array_equal(a.psd[r][1], b.psd[r][1]) for r in a.reactions)


def test_a_run_with_spectra_counts_views_of_its_blocks_as_copies(tmp_path, monkeypatch):
    """An ensemble's run with spectra hands its blocks (of 97 rows here) to the reducer as
    views of buffers reused for the next block: the run's counts are those of copied
    blocks, bit for bit (default reactions, N_casters and M12 included)."""
    import yaml

    from gaussopt.problem import resolve_problem
    from gaussopt.simulation import realisation as rel
    from gaussopt.simulation.jobs import realisation_seed
    from gaussopt.simulation.reduction import band_times

    raw = yaml.safe_load(resolve_problem("rough_road").read_text(encoding="utf-8"))
    raw["simulation"]["duration"] = 1.0
    raw["spectra"] = {"from": 0.2, "bins": 16}
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(raw), encoding="utf-8")
    pf, t = rel.ProblemFile.read(path), band_times(1.0, 1e-3)
    monkeypatch.setattr(rel, "BLOCK_ROWS", 97)
    views = [rel.run_realisation(rel.RunJob(pf, k, realisation_seed(3, k), t)) for k in range(2)]
    rows = rel.run_realisation_rows
    monkeypatch.setattr(rel, "run_realisation_rows", lambda *a, **kw: rows(*a, **{**kw, "block_views": False}))
    copies = [rel.run_realisation(rel.RunJob(pf, k, realisation_seed(3, k), t)) for k in range(2)]
    for a, b in zip(views, copies):
        assert a.success and b.success and a.spectra is not None
        sa, sb = a.spectra, b.spectra
        assert sa.del_ == sb.del_ and sa.cycles == sb.cycles and sa.damage == sb.damage
        for r in sa.reactions:
            assert sa.binned[r].width == sb.binned[r].width
            assert np.array_equal(sa.binned[r].cells, sb.binned[r].cells), r
        assert any(v > 0 for d in sa.del_.values() for v in d.values())
