"""Range spectra, range-mean matrices, exceedance and damage-equivalent loads of counted
cycles, accumulated block by block in bounded memory.

Binning with doubling edges
---------------------------
A spectrum needs the largest range, which a stream knows only at its end. The cycles are
therefore binned with one bin width w for both the range and the mean, a power of two
[the signal's unit]: a cycle goes to range bin floor(S / w) and mean bin floor(mean / w)
(exact, w being a power of two). The range bins are 0 ... bins - 1 (so every range is
below bins w); the mean bins are any ``bins`` consecutive integers. When a block brings a
cycle outside, w doubles and the bins merge in pairs (bin k goes to floor(k / 2)), which
is exactly the binning the doubled width gives from the start. The counts are kept as
integer half cycles, so merging and summing is exact. The width starts below what the
first cycles of non-zero range need and only doubles when cycles do not fit, so the final
width is the smallest power of two at which all the cycles fit both axes.

Damage-equivalent loads
-----------------------
DEL = (sum n_i S_i^M / N_ref)^(1/M) is computed from the unbinned ranges: each range is
split into S = m 2^e (m in [0.5, 1)) and n m^M is summed per binade e; at the end the
binades are combined relative to the largest, sum_e G_e 2^((e - e_max) M), and DEL =
2^e_max (that / N_ref)^(1/M). So a signal scaled by a power of two gives its DEL scaled by
exactly that, and no range overflows however large M.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .counting import Cycles, RainflowCounter, cycles_of


SMALL_BATCH = 256
"""Cycles up to which they are binned and summed in plain Python rather than by numpy
arrays (a run of a few seconds closes tens of cycles per reaction): the same numbers."""


class RangeMeanHistogram:
    """Cycles binned by range and mean with one doubling width (see the module
    docstring): ``cells`` maps (range bin, mean bin) to a count of half cycles."""

    def __init__(self, bins: int) -> None:
        if bins < 2:
            raise ValueError(f"bins: expected at least 2 (a halved single bin never merges), got {bins}")
        self.bins = int(bins)
        self.width: float | None = None
        """w [the signal's unit], a power of two; None while every cycle has range 0."""
        self.cells: dict[tuple[int, int], int] = {}
        self._flat: dict[float, int] = {}
        """Half cycles of range 0 by their mean, before a width is known."""

    def add(self, cycles: Cycles) -> None:
        if len(cycles) == 0:
            return
        if len(cycles) <= SMALL_BATCH and self.width is not None:
            self.add_values(cycles.range.tolist(), cycles.mean.tolist(), cycles.count.tolist())
            return
        halves = np.rint(cycles.count * 2.0).astype(np.int64)
        if self.width is None:
            if not np.any(cycles.range > 0.0):
                for m, h in zip(cycles.mean.tolist(), halves.tolist()):
                    self._flat[m] = self._flat.get(m, 0) + h
                return
            self._start(cycles)
        self._fit(cycles)
        ri = np.floor(cycles.range / self.width).astype(np.int64)
        mi = np.floor(cycles.mean / self.width).astype(np.int64)
        self._put(ri, mi, halves)

    def add_values(self, ranges: Sequence[float], means: Sequence[float], counts: Sequence[float]) -> None:
        """:meth:`add` of a few cycles given as lists, in plain Python (below
        :data:`SMALL_BATCH` cycles numpy's cost per call exceeds the work): the same cells,
        the same width."""
        if not ranges:
            return
        if self.width is None and not any(r > 0.0 for r in ranges):
            self.add(Cycles(np.array(ranges, dtype=float), np.array(means, dtype=float),
                            np.array(counts, dtype=float)))
            return
        r_max, m_lo, m_hi = max(ranges), min(means), max(means)
        if self.width is None:
            self._start_span(r_max, m_lo, m_hi)
        self._fit_span(r_max, m_lo, m_hi)
        w, sums = self.width, {}
        for r, m, c in zip(ranges, means, counts):
            key = (math.floor(r / w), math.floor(m / w))
            sums[key] = sums.get(key, 0) + round(2.0 * c)
        cells = self.cells
        for key in sorted(sums):  # the order :meth:`_put` adds them in
            if sums[key]:
                cells[key] = cells.get(key, 0) + sums[key]

    def _start(self, cycles: Cycles) -> None:
        self._start_span(float(np.max(cycles.range)), float(np.min(cycles.mean)), float(np.max(cycles.mean)))

    def _start_span(self, r_max: float, m_lo: float, m_hi: float) -> None:
        """The first width, from the first cycles of non-zero range: their largest range and
        their least and largest means."""
        span = max(r_max, m_hi - m_lo)
        self.width = math.ldexp(1.0, math.frexp(span / self.bins)[1] - 1)
        flat, self._flat = self._flat, {}
        if flat:
            means = np.array(list(flat), dtype=float)
            self._fit(Cycles(np.zeros(means.size), means, np.ones(means.size)))
            self._put(np.zeros(means.size, dtype=np.int64), np.floor(means / self.width).astype(np.int64),
                      np.array(list(flat.values()), dtype=np.int64))

    def _fit(self, cycles: Cycles) -> None:
        self._fit_span(float(np.max(cycles.range)), float(np.min(cycles.mean)), float(np.max(cycles.mean)))

    def _fit_span(self, r_max: float, m_lo: float, m_hi: float) -> None:
        """Double the width until the cells and new cycles of these largest range and least
        and largest means fit the bins."""
        if self.cells:
            m_lo_k = min(k for _, k in self.cells)
            m_hi_k = max(k for _, k in self.cells)
        while True:
            w = self.width
            lo, hi = math.floor(m_lo / w), math.floor(m_hi / w)
            if self.cells:
                lo, hi = min(lo, m_lo_k), max(hi, m_hi_k)
            if math.floor(r_max / w) < self.bins and hi - lo < self.bins:
                return
            self.width = 2.0 * w
            self.cells = merged = _halved(self.cells)
            if merged:
                m_lo_k, m_hi_k = m_lo_k >> 1, m_hi_k >> 1

    def _put(self, ri: np.ndarray, mi: np.ndarray, halves: np.ndarray) -> None:
        lo = int(mi.min())
        span = int(mi.max()) - lo + 1
        # the cells fit the bins on both axes (:meth:`_fit`): at most bins^2 keys
        sums = np.bincount(ri * span + (mi - lo), weights=halves)
        keys = np.flatnonzero(sums)
        for key, h in zip(keys.tolist(), np.rint(sums[keys]).astype(np.int64).tolist()):
            cell = (key // span, key % span + lo)
            self.cells[cell] = self.cells.get(cell, 0) + h

    def merge(self, other: "RangeMeanHistogram") -> None:
        """Add the cycles of ``other`` (of the same ``bins``): both go to the larger width,
        doubled further until the union fits; exactly the binning of all the cycles at
        that width."""
        if other.bins != self.bins:
            raise ValueError(f"merge: expected {self.bins} bins, got {other.bins}")
        if other.width is None:
            for m, h in other._flat.items():
                if self.width is None:
                    self._flat[m] = self._flat.get(m, 0) + h
                else:
                    self.add(Cycles(np.zeros(1), np.array([m]), np.array([h / 2.0])))
            return
        if self.width is None:
            flat, self._flat = self._flat, {}
            self.width, self.cells = other.width, dict(other.cells)
            for m, h in flat.items():
                self.add(Cycles(np.zeros(1), np.array([m]), np.array([h / 2.0])))
            return
        cells = dict(other.cells)
        width = other.width
        while width < self.width:
            cells = _halved(cells)
            width *= 2.0
        while self.width < width:
            self.cells = _halved(self.cells)
            self.width *= 2.0
        for key, h in cells.items():
            self.cells[key] = self.cells.get(key, 0) + h
        while True:
            r_hi = max(k[0] for k in self.cells)
            m_lo, m_hi = min(k[1] for k in self.cells), max(k[1] for k in self.cells)
            if r_hi < self.bins and m_hi - m_lo < self.bins:
                return
            self.cells = _halved(self.cells)
            self.width *= 2.0

    def binned(self) -> "Binned":
        """The binned cycles as arrays (:class:`Binned`): what pooling needs of a run."""
        keys = list(self.cells)  # one array call: a run's few cells
        cells = np.array([[k[0] for k in keys], [k[1] for k in keys], list(self.cells.values())],
                         dtype=np.int64).reshape(3, len(keys))
        return Binned(self.width, cells, dict(self._flat))

    @classmethod
    def from_binned(cls, bins: int, binned: "Binned") -> "RangeMeanHistogram":
        """The histogram of :meth:`binned` (of ``bins`` bins) again."""
        out = cls(bins)
        out.width = binned.width
        out.cells = {(int(a), int(b)): int(c) for a, b, c in
                     zip(binned.range_bins.tolist(), binned.mean_bins.tolist(), binned.halves.tolist())}
        out._flat = dict(binned.flat)
        return out

    def merge_binned(self, parts: Sequence["Binned"]) -> None:
        """Add the binned cycles of other histograms of the same ``bins``: the cells of
        all of them (this one's too) are brought to the largest width (bin k to
        floor(k / 2^j)), doubled further until the union fits, and summed, in a few array
        operations. The width is then the smallest power of two, at least every part's,
        at which the union fits, the one :meth:`merge` of each part in turn reaches (the
        fit only gets easier as the width doubles): the cells are exactly the same."""
        parts = [p for p in parts if p.width is not None or p.flat]
        if self._flat or any(p.flat or p.width is None for p in parts):  # cycles of range 0 only: rare
            for p in parts:
                self.merge(RangeMeanHistogram.from_binned(self.bins, p))
            return
        parts = [p for p in parts if p.halves.size]
        if not parts:
            return
        if self.cells:
            parts.append(self.binned())
        top = max(math.frexp(p.width)[1] for p in parts)
        shifts = [top - math.frexp(p.width)[1] for p in parts]
        r = np.concatenate([p.range_bins >> k for p, k in zip(parts, shifts)])
        m = np.concatenate([p.mean_bins >> k for p, k in zip(parts, shifts)])
        h = np.concatenate([p.halves for p in parts])
        width = math.ldexp(0.5, top)
        while int(r.max()) >= self.bins or int(m.max()) - int(m.min()) >= self.bins:
            r, m, width = r >> 1, m >> 1, 2.0 * width
        lo = int(m.min())
        span = int(m.max()) - lo + 1
        key = r * span + (m - lo)
        order = np.argsort(key, kind="stable")
        key, h = key[order], h[order]
        starts = np.flatnonzero(np.concatenate(([True], key[1:] != key[:-1])))
        sums = np.add.reduceat(h, starts)
        keys = key[starts]
        self.width = width
        self.cells = {(k // span, k % span + lo): v for k, v in zip(keys.tolist(), sums.tolist())}

    def _final(self) -> tuple[float, dict[tuple[int, int], int]]:
        if self.width is not None:
            return self.width, self.cells
        if not self._flat:
            return 1.0, {}
        means = np.array(list(self._flat), dtype=float)
        span = max(float(np.max(np.abs(means))), 1e-300)
        w = math.ldexp(1.0, math.frexp(span)[1])
        cells: dict[tuple[int, int], int] = {}
        for m, h in self._flat.items():
            key = (0, math.floor(m / w))
            cells[key] = cells.get(key, 0) + h
        return w, cells

    def spectrum(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(range_low, range_high, cycles), each ``(bins,)``: the range spectrum."""
        w, cells = self._final()
        k = np.arange(self.bins)
        counts = np.zeros(self.bins, dtype=np.int64)
        for (r, _), h in cells.items():
            counts[r] += h
        return k * w, (k + 1) * w, counts / 2.0

    def range_mean(self) -> dict[str, np.ndarray]:
        """The range-mean matrix as a long table over the occupied cells, sorted by range
        then mean: ``range_low, range_high, mean_low, mean_high, cycles``."""
        w, cells = self._final()
        keys = sorted(cells)
        r = np.array([k[0] for k in keys], dtype=float)
        m = np.array([k[1] for k in keys], dtype=float)
        c = np.array([cells[k] for k in keys], dtype=float) / 2.0
        return {"range_low": r * w, "range_high": (r + 1) * w, "mean_low": m * w, "mean_high": (m + 1) * w,
                "cycles": c}


@dataclass(frozen=True)
class Binned:
    """A histogram's binned cycles as arrays (:meth:`RangeMeanHistogram.binned`): small to
    send from a worker, quick to pool."""

    width: float | None
    """w [the signal's unit], a power of two; None while every cycle has range 0."""
    cells: np.ndarray
    """(3, cells) int64: each occupied cell's range bin, mean bin and count of half cycles."""
    flat: dict
    """Half cycles of range 0 by their mean, before a width is known."""

    @property
    def range_bins(self) -> np.ndarray:
        return self.cells[0]

    @property
    def mean_bins(self) -> np.ndarray:
        return self.cells[1]

    @property
    def halves(self) -> np.ndarray:
        return self.cells[2]


def cell_arrays(cells: dict[tuple[int, int], int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(range bins, mean bins, half cycles) of the cells, int64 arrays in the dict's order."""
    n = len(cells)
    if n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    keys = np.array(list(cells), dtype=np.int64).reshape(n, 2)
    return keys[:, 0].copy(), keys[:, 1].copy(), np.fromiter(cells.values(), dtype=np.int64, count=n)


def _halved(cells: dict[tuple[int, int], int]) -> dict[tuple[int, int], int]:
    """The cells at twice the width: bin k goes to floor(k / 2) on both axes."""
    merged: dict[tuple[int, int], int] = {}
    for (r, m), h in cells.items():
        key = (r >> 1, m >> 1)
        merged[key] = merged.get(key, 0) + h
    return merged


def exceedance(range_low: np.ndarray, cycles: np.ndarray) -> np.ndarray:
    """Cumulative exceedance: the cycles of range at least ``range_low[k]`` (the counts of
    bin k and above), ``(bins,)``."""
    return np.cumsum(np.asarray(cycles, dtype=float)[::-1])[::-1]


def split(cycles: Cycles) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The cycles of non-zero range as S = m 2^e: (m, their counts, the distinct binades e,
    the index of each cycle's binade among them)."""
    keep = cycles.range > 0.0
    m, e = np.frexp(cycles.range[keep])
    if e.size == 0:
        return m, cycles.count[keep], e, e
    lo = int(e.min())
    present = np.flatnonzero(np.bincount(e - lo))
    index = np.zeros(int(present[-1]) + 1, dtype=np.int64)
    index[present] = np.arange(present.size)
    return m, cycles.count[keep], present + lo, index[e - lo]


class DamageSum:
    """sum n_i S_i^M of counted cycles for one Wöhler exponent M, by binade (see the
    module docstring)."""

    def __init__(self, exponent: float) -> None:
        if not exponent > 0.0:
            raise ValueError(f"Wöhler exponent: expected a positive number, got {exponent!r}")
        self.exponent = float(exponent)
        self.by_binade: dict[int, float] = {}

    def add(self, cycles: Cycles) -> None:
        self.add_split(*split(cycles))

    def add_split(self, mantissa: np.ndarray, counts: np.ndarray, binades: np.ndarray, inverse: np.ndarray) -> None:
        """Add cycles given as :func:`split` gives them."""
        if binades.size == 0:
            return
        sums = np.bincount(inverse, weights=counts * mantissa ** self.exponent, minlength=binades.size)
        for k, v in zip(binades.tolist(), sums.tolist()):
            self.by_binade[k] = self.by_binade.get(k, 0.0) + v

    def add_pairs(self, pairs: Sequence[tuple[tuple[float, int], float]], powers: Sequence[float]) -> None:
        """Add cycles given as ((m, e), n) with S = m 2^e, and m^M of each: the sums of
        :meth:`add_split` (n m^M added per binade in the cycles' order, then to the
        binades' sums in their order)."""
        sums: dict[int, float] = {}
        for ((_, e), n), p in zip(pairs, powers):
            sums[e] = sums.get(e, 0.0) + n * p
        own = self.by_binade
        for k in sorted(sums):
            own[k] = own.get(k, 0.0) + sums[k]

    def merge(self, other: "DamageSum") -> None:
        """Add the sums of ``other`` (of the same exponent)."""
        if other.exponent != self.exponent:
            raise ValueError(f"merge: expected exponent {self.exponent!r}, got {other.exponent!r}")
        self.add_sums(other.by_binade)

    def add_sums(self, by_binade: dict[int, float]) -> None:
        """Add sums by binade (another :attr:`by_binade` of the same exponent)."""
        own = self.by_binade
        for k, v in by_binade.items():
            own[k] = own.get(k, 0.0) + v

    def scaled(self) -> tuple[float, int]:
        """(D, e_max) with sum n_i S_i^M = D 2^(e_max M); (0, 0) without cycles."""
        if not self.by_binade:
            return 0.0, 0
        top = max(self.by_binade)
        keys = sorted(self.by_binade)
        total = 0.0
        for k in keys:
            total += self.by_binade[k] * 2.0 ** ((k - top) * self.exponent)
        return total, top

    def total(self) -> float:
        """sum n_i S_i^M [unit^M] (inf where it overflows)."""
        d, top = self.scaled()
        with np.errstate(over="ignore"):
            return float(d * np.exp2(np.float64(top) * self.exponent)) if d else 0.0

    def equivalent(self, reference_cycles: float) -> float:
        """DEL = (sum n_i S_i^M / N_ref)^(1/M) [the signal's unit]."""
        if not reference_cycles > 0.0:
            raise ValueError(f"reference cycles: expected a positive number, got {reference_cycles!r}")
        d, top = self.scaled()
        if d == 0.0:
            return 0.0
        return math.ldexp((d / reference_cycles) ** (1.0 / self.exponent), top)


def exponent_key(exponent: float) -> str:
    """The exponent as a key: ``"3"`` for 3.0, ``"3.5"`` for 3.5."""
    x = float(exponent)
    return str(int(x)) if x.is_integer() else repr(x)


GATE_CHUNK = 128
"""Samples per stretch that the hysteresis gate keeps or leaves out whole."""
GATE_REL = 1e-12
"""The hysteresis gate of a reaction as a share of the robot's weight [N] (a moment's: of
the weight times 1 m [N m]): far above the rounding of the reactions (1e-16 of their
terms, 1e-14 N for a robot of 60 kg), far below any load worth counting."""
HELD_CYCLES = 65536
"""Cycles a spectrum holds before it bins and sums them (bounded memory, few calls)."""


def chunk_bounds(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The least and the largest sample of each stretch of :data:`GATE_CHUNK` samples of
    each row of ``x`` (rows, n), the last stretch filled up with the row's last sample:
    (rows, stretches) each."""
    rows, n = x.shape
    k = GATE_CHUNK
    m = -(-n // k)
    if m * k != n:
        x = np.concatenate([x, np.repeat(x[:, -1:], m * k - n, axis=1)], axis=1)
    chunks = x.reshape(rows, m, k)
    return chunks.min(axis=2), chunks.max(axis=2)


@dataclass
class ReactionSpectrum:
    """Everything counted for one reaction: the counter, the binned cycles and the damage
    sums. :meth:`feed` takes the samples in blocks, :meth:`finish` ends the series."""

    name: str
    exponents: Sequence[float]
    bins: int
    gate: float = 0.0
    """Hysteresis gate [the reaction's unit]: stretches of samples within it of the last
    one kept are rounding and left out (see :meth:`_gated`); 0 counts every sample."""

    def __post_init__(self) -> None:
        self.counter = RainflowCounter()
        self.histogram = RangeMeanHistogram(self.bins)
        self.damage = [DamageSum(m) for m in self.exponents]
        self.cycles = 0.0
        """Counted cycles so far (half cycles as 0.5)."""
        self.samples = 0
        self._done = False
        self._held: list[Cycles] = []
        self._items: list[tuple] = []
        """The cycles held while they are few (:data:`SMALL_BATCH`), as the package's items."""
        self._held_n = 0
        self._ref: float | None = None

    def _add(self, items: list[tuple]) -> None:
        """Keep the cycles (the package's items); they are binned and summed once
        :data:`HELD_CYCLES` are held, and at the end (a run's few blocks are binned in one
        go). While they are at most :data:`SMALL_BATCH` they are kept as items, then as
        arrays."""
        if not items:
            return
        self._held_n += len(items)
        if not self._held and self._held_n <= SMALL_BATCH:
            self._items += items
            return
        if self._items:
            self._held.append(cycles_of(self._items))
            self._items = []
        self._held.append(cycles_of(items))
        if self._held_n >= HELD_CYCLES:
            self._flush()

    def _flush(self) -> None:
        if self._items:
            items, self._items, self._held_n = self._items, [], 0
            self._flush_values([it[0] for it in items], [it[1] for it in items], [it[2] for it in items])
            return
        if not self._held:
            return
        held, self._held, self._held_n = self._held, [], 0
        cycles = held[0] if len(held) == 1 else Cycles(
            np.concatenate([c.range for c in held]), np.concatenate([c.mean for c in held]),
            np.concatenate([c.count for c in held]))
        self.histogram.add(cycles)
        parts = split(cycles)
        for d in self.damage:
            d.add_split(*parts)
        self.cycles += float(np.sum(cycles.count))

    def _flush_values(self, ranges: list[float], means: list[float], counts: list[float]) -> None:
        """:meth:`_flush` of a few cycles as lists (:data:`SMALL_BATCH`): the same cells and
        the same damage sums, bit for bit (the mantissas' powers by numpy, as :func:`split`
        and :meth:`DamageSum.add_split` take them; the sums per binade in the same order)."""
        self.histogram.add_values(ranges, means, counts)
        pairs = [(math.frexp(r), c) for r, c in zip(ranges, counts) if r > 0.0]
        if pairs:
            mantissa = np.array([me[0] for me, _ in pairs])
            for d in self.damage:
                d.add_pairs(pairs, (mantissa ** d.exponent).tolist())
        self.cycles += float(sum(counts))

    def feed(self, values: np.ndarray, bounds: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Count a block of samples; ``bounds``: their :func:`chunk_bounds`, if at hand."""
        values = np.asarray(values, dtype=float)
        self.samples += values.size
        if self.gate > 0.0:
            values = self._gated(values, bounds)
        self._add(self.counter.feed_items(values))

    def _gated(self, x: np.ndarray, bounds: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """The samples less the stretches of :data:`GATE_CHUNK` samples that stay within
        ``gate`` of the last sample kept (rounding: they can only close cycles of range
        below the gate, and move a larger cycle's extreme by less than it). ``bounds``:
        the stretches' least and largest samples (:func:`chunk_bounds`), if at hand."""
        n, k = x.size, GATE_CHUNK
        if n == 0:
            return x
        m = -(-n // k)
        if bounds is None:
            lo, hi = (b[0] for b in chunk_bounds(x[None, :]))
        else:
            lo, hi = bounds
        quiet = np.flatnonzero(hi - lo < self.gate)  # only these can be left out
        ref = self._ref
        self._ref = float(x[-1])
        if quiet.size == 0:
            return x
        keep = [True] * m
        last = x[np.minimum(np.arange(1, m + 1) * k, n) - 1].tolist()  # each stretch's last sample
        lo_q, hi_q = lo[quiet].tolist(), hi[quiet].tolist()
        for j, low, high in zip(quiet.tolist(), lo_q, hi_q):
            if j > 0 and keep[j - 1]:
                ref = last[j - 1]
            if ref is not None and max(high, ref) - min(low, ref) < self.gate:
                keep[j] = False
            else:
                ref = last[j]
        if not keep[-1]:
            self._ref = ref
        if all(keep):
            return x
        return x[np.repeat(np.array(keep), k)[:n]]

    def finish(self) -> None:
        if not self._done:
            self._add(self.counter.finish_items())
            self._flush()
            self._done = True

    def merge(self, other: "ReactionSpectrum") -> None:
        """Pool the cycles of ``other`` (a finished spectrum of the same reaction and
        settings, another run) into this one."""
        self.histogram.merge(other.histogram)
        for d, o in zip(self.damage, other.damage):
            d.merge(o)
        self.cycles += other.cycles
        self.samples += other.samples

    def equivalent_loads(self, reference_cycles: float) -> dict[str, float]:
        """DEL per exponent key (:func:`exponent_key`) [the reaction's unit]."""
        return {exponent_key(d.exponent): d.equivalent(reference_cycles) for d in self.damage}
