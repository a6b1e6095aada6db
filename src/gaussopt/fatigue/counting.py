"""Rainflow cycle counting after ASTM E1049-85 (section 5.4.4), streamed in blocks.

The counting itself is the ``rainflow`` package's (:func:`rainflow.extract_cycles`, the
standard's three-point rule with the starting point): this module feeds it a series block
by block and keeps between blocks only what the standard leaves open, so that memory does
not grow with the length of the series and the cycles are exactly those of counting the
whole series at once.

How the residue is carried
--------------------------
- The turning points (reversals) are found by :class:`ReversalStream` with the same
  arithmetic as :func:`rainflow.reversals` (repeated values collapsed, a point is a
  reversal where the product of the differences on its two sides is negative, the first and
  the last sample are points), vectorised over a block. A block's last distinct value is a
  reversal only once the next different sample is known: it is held back until then.
- :class:`RainflowCounter` gives :func:`rainflow.extract_cycles` the residue of the blocks
  before (the points the counting has not closed, whose ranges decrease strictly: tens of
  points for a random walk of 200,000 samples) followed by the reversals found since (once
  there are :data:`DEFER_POINTS` of them, else at the end). The package counts what it
  can and then counts every point left as a half cycle; those trailing half cycles are
  not kept, their points become the new residue.
  They are the last items of the package's output, each starting where the one before
  ends, with ranges that decrease strictly (the standard's stack: a range not smaller than
  the one before it would have been counted), which is how they are told apart from a half
  cycle the standard counted on the way.
- :meth:`RainflowCounter.finish` counts the residue, the reversals waiting and the
  held-back last sample as the package counts the end of a series: every range left is a
  half cycle.

Half cycles count 0.5 and full cycles 1.0, as the package gives them and as the damage
sum of a damage-equivalent load takes them (sum n_i S_i^M with n_i in {0.5, 1}).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import rainflow


@dataclass(frozen=True)
class Cycles:
    """Counted cycles, as arrays of one length ``(n,)``."""

    range: np.ndarray
    """S: the cycle's range, peak to valley [the signal's unit]."""
    mean: np.ndarray
    """The cycle's mean, (peak + valley) / 2 [the signal's unit]."""
    count: np.ndarray
    """1.0 for a full cycle, 0.5 for a half cycle."""

    @staticmethod
    def empty() -> "Cycles":
        return Cycles(np.zeros(0), np.zeros(0), np.zeros(0))

    def __len__(self) -> int:
        return int(self.range.shape[0])


def cycles_of(items: list[tuple]) -> Cycles:
    """The package's items (range, mean, count, start, end) as :class:`Cycles`."""
    return _cycles(items)


def _cycles(items: list[tuple]) -> Cycles:
    if not items:
        return Cycles.empty()
    arr = np.array([(r, m, c) for r, m, c, _, _ in items], dtype=float).reshape(-1, 3)
    return Cycles(arr[:, 0].copy(), arr[:, 1].copy(), arr[:, 2].copy())


class ReversalStream:
    """The reversals of a series fed in blocks, as :func:`rainflow.reversals` finds them
    in the whole series (values only).

    :meth:`feed` returns the reversals a block confirms; the block's last distinct value
    is held back (:attr:`pending`) until a later sample shows whether it is one;
    :meth:`finish` returns what the end of the series adds (the last sample)."""

    def __init__(self) -> None:
        self.samples = 0
        self.pending: float | None = None
        """The last distinct value seen, not yet known to be a reversal."""
        self._slope = 0.0
        """The last non-zero difference (0 before the series has one)."""

    def feed(self, block: np.ndarray) -> np.ndarray:
        x = np.asarray(block, dtype=float).ravel()
        if x.size == 0:
            return np.zeros(0)
        first = self.samples == 0
        self.samples += x.size
        y = x if first else np.concatenate(([self.pending], x))
        keep = np.empty(y.size, dtype=bool)
        keep[0] = True
        np.not_equal(y[1:], y[:-1], out=keep[1:])
        y = y[keep]
        d = np.diff(y)
        turn = d[:-1] * d[1:] < 0.0
        parts = []
        if first:
            parts.append(y[:1])
        elif d.size and self._slope * d[0] < 0.0:
            parts.append(y[:1])
        parts.append(y[1:-1][turn])
        if d.size:
            self._slope = float(d[-1])
        self.pending = float(y[-1])
        return np.concatenate(parts)

    def finish(self) -> np.ndarray:
        """The end of the series: its last sample, a point of the series (none for a
        series of fewer than two samples, which has no reversals at all)."""
        if self.samples < 2:
            return np.zeros(0)
        return np.array([self.pending])


DEFER_POINTS = 2048
"""Reversals a counter collects before it counts them after its residue: a run of a few
seconds is counted once, at its end, rather than once a block and again at the end for
the residue (the same cycles: counting in fewer blocks is counting the same series)."""


class RainflowCounter:
    """ASTM E1049-85 rainflow counting of a series fed in blocks (see the module
    docstring): :meth:`feed` returns the cycles a block closes once :attr:`defer`
    reversals have come since the last count (none before), :meth:`finish` the rest and
    the half cycles left at the end. Together they are exactly the cycles of
    ``rainflow.extract_cycles(whole_series)``, in its order."""

    def __init__(self, defer: int = DEFER_POINTS) -> None:
        self.reversals = ReversalStream()
        self.residue: list[float] = []
        """The points the counting has left open (the standard's stack)."""
        self.defer = int(defer)
        """Reversals collected before they are counted (0: each block's at once)."""
        self.waiting: list[float] = []
        """The reversals found since the last count, fewer than :attr:`defer`."""

    def feed(self, block: np.ndarray) -> Cycles:
        return _cycles(self.feed_items(block))

    def feed_items(self, block: np.ndarray) -> list[tuple]:
        """:meth:`feed`, the cycles as the package's items (range, mean, count, start,
        end; the indices are into the points counted, not the samples)."""
        new = self.reversals.feed(block)
        if new.size == 0:
            return []
        self.waiting += new.tolist()
        if len(self.waiting) < self.defer:
            return []
        points, self.waiting = self.residue + self.waiting, []
        items = list(rainflow.extract_cycles(points))
        tail = _open_tail(items, len(points) - 1)
        self.residue = [points[items[k][3]] for k in range(len(items) - tail, len(items))] + [points[-1]]
        return items[: len(items) - tail]

    def finish(self) -> Cycles:
        """The cycles the end of the series closes: every range left is a half cycle."""
        return _cycles(self.finish_items())

    def finish_items(self) -> list[tuple]:
        """:meth:`finish`, the cycles as the package's items (:meth:`feed_items`)."""
        points = self.residue + self.waiting + self.reversals.finish().tolist()
        self.residue, self.waiting = [], []
        if len(points) < 2:
            return []
        return list(rainflow.extract_cycles(points))


def _open_tail(items: list[tuple], last: int) -> int:
    """How many of the package's last items are the half cycles of the points left open:
    a chain of half cycles ending at point ``last``, each starting where the one before
    ends, with ranges decreasing strictly towards the end."""
    n, end, below = 0, last, -1.0
    for rng, _mean, count, i1, i2 in reversed(items):
        if count != 0.5 or i2 != end or not rng > below:
            break
        n, end, below = n + 1, i1, rng
    return n


def count_cycles(series: np.ndarray) -> Cycles:
    """The cycles of a whole series at once (``rainflow.extract_cycles``)."""
    return _cycles(list(rainflow.extract_cycles(np.asarray(series, dtype=float).tolist())))
