"""Random disturbing forces: rough roads (eq. 17) and abrupt load changes (Fig. 4).

Every random quantity is drawn from a ``numpy.random.Generator`` seeded by the problem's
``seed`` (or the ensemble's), so the same seed gives the same numbers.

Roads
-----
A road is the height h [m] against the distance travelled s [m], constant beyond its ends
(the robot starts at s = 0). The model reads it as a piecewise polynomial, in windows of a
fixed number of pieces that the simulator moves with the robot (:meth:`Road.window`; a piece
is ``(s_k, a_0, ..., a_5)``, h = sum_j a_j (s - s_k)^j, see
:func:`gaussopt.model.graph.piece_height`), so that a road of any length or resolution costs
the same to step on.

- :class:`SampledRoad`: samples h_j at s_j = j ds (the generated roads: ``bumps`` and
  ``iso8608``), made only as far as the robot gets, and read through the *quintic spline*
  that interpolates them: C4, so that RK4 keeps its fourth order across the samples (a
  piecewise-linear table would make the road's slope h', which enters eq. 17 through the
  damping, jump at every sample, and RK4 first order there). The spline's coefficients come
  from the samples by the spline's exact inverse filter (:func:`quintic_taps`), truncated
  where its taps fall below 1e-21, so every piece is a fixed function of the samples near it
  whatever window it is computed in.
- :class:`TableRoad`: a table given in the problem file, linear in between as written. Its
  kinks are real corners of the road; the simulator splits its steps at them, as it does at
  voltage switches (:data:`Road.kinks`).
"""

from __future__ import annotations

import math
from dataclasses import replace
from fractions import Fraction

import numpy as np

from ..problem.frozen import frozen
from ..model.graph import FAR, PIECE
from ..problem.robot import Robot, with_payload
from ..problem.specs import BumpsSpec, Disturbances, ISO8608_GD0, ISO8608_N0, Iso8608Spec, RoadSpec


@frozen
class RoadWindow:
    """A window of a road's pieces: the model's road input (see
    :func:`gaussopt.model.graph.window_piece`). Its arrays are read-only: a window is
    replaced, never changed."""

    grid: np.ndarray
    """Breakpoints (n + 1,) [m], strictly increasing: piece k holds grid[k] <= s < grid[k + 1]."""
    pieces: np.ndarray
    """(PIECE n,): piece k is ``pieces[PIECE k : PIECE (k + 1)]``, (s_k, a_0, ..., a_5)."""
    lo: float
    """The window is valid (its pieces are the road's) for lo <= s < hi [m]."""
    hi: float

    @property
    def n(self) -> int:
        return len(self.grid) - 1

    def holds(self, a: float, b: float) -> bool:
        """Whether [a, b] lies in the window's valid range."""
        return self.lo <= a and b < self.hi

    def piece(self, s: float) -> np.ndarray:
        """The piece under s (PIECE,), as the model finds it (clipped to the window)."""
        k = int(np.searchsorted(self.grid, s, side="right")) - 1
        k = min(max(k, 0), self.n - 1)
        return self.pieces[PIECE * k : PIECE * (k + 1)]


def _frozen(*arrays):
    for a in arrays:
        a.setflags(write=False)
    return arrays


def eval_pieces(pieces: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """h [m] and dh/ds [-] of pieces (n, PIECE) at s (n,) (Horner, as the model)."""
    t = s - pieces[:, 0]
    h = pieces[:, 6].copy()
    for j in (5, 4, 3, 2, 1):
        h = pieces[:, j] + t * h
    dh = 5 * pieces[:, 6]
    for j in (4, 3, 2, 1):
        dh = j * pieces[:, j + 1] + t * dh
    return h, dh


class Road:
    """A road profile under the robot (eq. 17); see the module docstring."""

    uniform: bool = False
    """Whether its windows have equally spaced breakpoints (the model then finds a piece by
    arithmetic instead of a binary search)."""
    kinks: np.ndarray = np.zeros(0)
    """Distances [m] at which the road's slope jumps (sorted): the simulator splits steps
    there. Empty for a smooth road."""

    def window(self, s: float, n: int, ahead: float = 0.5) -> RoadWindow:
        """The model's road input around s.

        Parameters
        ----------
        s : float
            Distance travelled [m].
        n : int
            Pieces (the model's window size).
        ahead : float
            About this fraction of the window lies beyond s (0.5: s in the middle; 7/8 for a
            robot moving forward).

        Returns
        -------
        RoadWindow
            Valid at s.
        """
        raise NotImplementedError

    def same_window(self, win: RoadWindow) -> RoadWindow:
        """A window of this road over the breakpoints of ``win`` (a window of a road of the
        same spacing, or of the same table)."""
        raise NotImplementedError

    def pieces_at(self, s: np.ndarray) -> np.ndarray:
        """The road's pieces under distances.

        Parameters
        ----------
        s : ndarray (m,)
            Distances travelled [m].

        Returns
        -------
        ndarray (m, PIECE)
            The piece under each, ``(s_k, a_0, ..., a_5)`` (see
            :func:`gaussopt.model.graph.piece_height`).
        """
        raise NotImplementedError

    def height(self, s) -> np.ndarray:
        """h [m] at the distances s [m] (the model's road)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        return eval_pieces(self.pieces_at(s), s)[0]

    def slope(self, s) -> np.ndarray:
        """dh/ds [-] at the distances s [m]."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        return eval_pieces(self.pieces_at(s), s)[1]


class TableRoad(Road):
    """A road table (s_k, h_k), linear in between and constant beyond both ends: pieces
    (-inf, s_0), [s_0, s_1), ..., [s_(n-1), inf). Its kinks are the table's points."""

    def __init__(self, s, h):
        s = np.asarray(s, dtype=float)
        h = np.asarray(h, dtype=float)
        if s.ndim != 1 or s.shape != h.shape or len(s) < 1 or not np.all(np.diff(s) > 0):
            raise ValueError("a road table needs as many heights as distances, the distances increasing")
        self.s, self.h = _frozen(s.copy(), h.copy())
        self.kinks = self.s
        npc = len(s) + 1
        pieces = np.zeros((npc, PIECE))
        pieces[0, 0], pieces[0, 1] = s[0], h[0]
        pieces[1:-1, 0], pieces[1:-1, 1] = s[:-1], h[:-1]
        pieces[1:-1, 2] = np.diff(h) / np.diff(s)
        pieces[-1, 0], pieces[-1, 1] = s[-1], h[-1]
        self._pieces = pieces
        self._breaks = np.concatenate([[-FAR], s, [FAR]])

    @property
    def n_pieces(self) -> int:
        return len(self._pieces)

    def index(self, s, side: str = "right") -> np.ndarray:
        """The piece index under each s: at a point of the table, the piece after it
        (``side="right"``) or before it (``"left"``)."""
        return np.clip(np.searchsorted(self._breaks, s, side=side) - 1, 0, self.n_pieces - 1)

    def piece(self, k: int) -> np.ndarray:
        """Piece k (PIECE,)."""
        return self._pieces[k]

    def window(self, s: float, n: int, ahead: float = 0.5) -> RoadWindow:
        k = int(self.index(s))
        k0 = min(max(k - int(round(n * (1.0 - ahead))), 0), max(self.n_pieces - n, 0))
        return self._window_from(k0, n)

    def _window_from(self, k0: int, n: int) -> RoadWindow:
        k1 = min(k0 + n, self.n_pieces)
        grid = self._breaks[k0 : k1 + 1]
        pieces = self._pieces[k0:k1]
        extra = n - (k1 - k0)
        if extra:  # pad with the last piece, beyond every distance the robot reaches
            grid = np.concatenate([grid, FAR + np.arange(1.0, extra + 1.0)])
            pieces = np.vstack([pieces, np.repeat(pieces[-1:], extra, axis=0)])
        lo = -np.inf if k0 == 0 else float(self._breaks[k0])
        hi = np.inf if k1 == self.n_pieces else float(self._breaks[k1])
        return RoadWindow(*_frozen(np.array(grid, dtype=float), np.ascontiguousarray(pieces).ravel()), lo, hi)

    def same_window(self, win: RoadWindow) -> RoadWindow:
        return self._window_from(int(self.index(win.grid[0])), win.n)

    def locked(self, k: int, n: int) -> RoadWindow:
        """A window of n pieces that reads piece k wherever s is (extended beyond its ends):
        a step between two kinks is taken on the polynomial of its own piece."""
        grid = np.concatenate([[-FAR], FAR + np.arange(0.0, n)])
        pieces = np.repeat(self._pieces[k : k + 1], n, axis=0).ravel()
        return RoadWindow(*_frozen(grid, pieces), -np.inf, np.inf)

    def piece_range(self, k: int) -> tuple[float, float]:
        """[lo, hi) of piece k [m]."""
        return float(self._breaks[k]), float(self._breaks[k + 1])

    def pieces_at(self, s: np.ndarray) -> np.ndarray:
        return self._pieces[self.index(np.asarray(s, dtype=float))]


# ---- the quintic spline of uniform samples ---------------------------------------------

SPLINE_REACH = 64
"""Taps on each side of the spline's inverse filter: they decay as 0.4306^k, below 1e-22
of the central tap beyond this."""


def _beta5_segment_matrix() -> np.ndarray:
    """M (6, 6): on the interval [j, j + 1) the spline sum_m c_m beta5(u - m) of the cardinal
    quintic B-spline is sum_i alpha_i u^i with alpha = M (c_(j-2), ..., c_(j+3)), u = s/ds - j.
    From beta5(x) = 1/120 sum_k (-1)^k C(6, k) (x + 3 - k)_+^5, exactly."""
    M = [[Fraction(0)] * 6 for _ in range(6)]
    for col, m in enumerate(range(-2, 4)):
        for k in range(7):
            d = 3 - m - k  # (u + d)^5 is active on [0, 1) when d >= 0
            if d < 0:
                continue
            w = Fraction((-1) ** k * math.comb(6, k), 120)
            for i in range(6):
                M[i][col] += w * math.comb(5, i) * Fraction(d) ** (5 - i)
    return np.array([[float(v) for v in row] for row in M])


BETA5_SEGMENT = _beta5_segment_matrix()
BETA5_AT_INTEGERS = np.array([1.0, 26.0, 66.0, 26.0, 1.0]) / 120.0
"""beta5(-2 ... 2): the quintic spline through samples h_j has coefficients c with
sum_k beta5(k) c_(j-k) = h_j."""


def quintic_taps(reach: int = SPLINE_REACH) -> np.ndarray:
    """The taps g_(-reach ... reach) of the inverse of the filter :data:`BETA5_AT_INTEGERS`
    (c_j = sum_k g_k h_(j+k) for a sequence infinite both ways), from a banded solve on a
    grid wide enough that its ends do not reach the centre."""
    n = 2 * (4 * reach) + 1
    A = np.zeros((n, n))
    for d, v in zip(range(-2, 3), BETA5_AT_INTEGERS):
        A += np.diag(np.full(n - abs(d), v), d)
    e = np.zeros(n)
    e[n // 2] = 1.0
    g = np.linalg.solve(A, e)
    return g[n // 2 - reach : n // 2 + reach + 1].copy()


_TAPS: list[np.ndarray] = []


def spline_taps() -> np.ndarray:
    """:func:`quintic_taps` of :data:`SPLINE_REACH`, solved once per process when a sampled
    road is first read (not on import: a dense solve of 513 unknowns)."""
    if not _TAPS:
        _TAPS.append(quintic_taps())
    return _TAPS[0]


class SampledRoad(Road):
    """Samples h_j at s_j = j ds, j = 0 ... n_samples - 1 (constant beyond both ends), read
    through their quintic spline (see the module docstring). The samples come from
    ``source(j_lo, j_hi)`` (0 <= j_lo < j_hi <= n_samples), made only when a window or a
    piece needs them."""

    uniform = True

    PIECE_BLOCK = 512
    """Pieces are computed in aligned blocks of this many and kept (see :meth:`_pieces`)."""
    KEPT_BLOCKS = 32
    """Blocks kept, the most recently used (about 0.9 MB)."""
    RUN_BLOCKS = 8
    """New consecutive blocks computed in one go, at most (see :meth:`_compute_missing`)."""

    def __init__(self, ds: float, n_samples: int, source):
        self.ds = float(ds)
        self.n_samples = int(n_samples)
        self.source = source
        self.kinks = np.zeros(0)
        self._blocks: dict[int, np.ndarray] = {}

    def samples(self, j_lo: int, j_hi: int) -> np.ndarray:
        """h_j for j_lo <= j < j_hi (any integers: the end values beyond the ends) [m]."""
        out = np.empty(j_hi - j_lo)
        a, b = max(j_lo, 0), min(j_hi, self.n_samples)
        if a < b:
            out[a - j_lo : b - j_lo] = self.source(a, b)
        if j_lo < 0:
            out[: min(-j_lo, len(out))] = self.source(0, 1)[0]
        if j_hi > self.n_samples:
            out[max(self.n_samples - j_lo, 0) :] = self.source(self.n_samples - 1, self.n_samples)[0]
        return out

    def pieces(self, j0: int, n: int) -> np.ndarray:
        """Pieces j0 ... j0 + n - 1 (n, PIECE): piece j on [j ds, (j + 1) ds)."""
        # beyond the reach of the samples, every piece is the same function of the same end
        # value: computed once, to the same bits as the general case
        R, last = SPLINE_REACH, self.n_samples - 1
        lo_flat, hi_flat = -(R + 3), last + R + 2  # pieces j < lo_flat, j > hi_flat see one value only
        a, b = max(j0, lo_flat), min(j0 + n, hi_flat + 1)
        if a > j0 or b < j0 + n:
            out = np.empty((n, PIECE))
            if b > a:
                out[a - j0 : b - j0] = self._pieces(a, b - a)
            for lo, hi, at in ((j0, min(a, j0 + n), lo_flat - 1), (max(b, j0), j0 + n, hi_flat + 1)):
                if hi > lo:
                    out[lo - j0 : hi - j0] = self._pieces(at, 1)[0]
                    out[lo - j0 : hi - j0, 0] = np.arange(lo, hi) * self.ds
            return out
        return self._pieces(j0, n)

    def _pieces(self, j0: int, n: int) -> np.ndarray:
        """Pieces j0 ... j0 + n - 1 from the blocks of :data:`PIECE_BLOCK` pieces that hold
        them, each computed once (:meth:`_compute_pieces`) and kept: the windows of the loop
        and of the event path and the pieces under a block's rows overlap, and a block of
        pieces costs about as much as one piece (the spline's 129 taps are 129 array
        operations). Every piece is the same function of the samples near it whichever
        block it is computed in, so the numbers do not change."""
        B = self.PIECE_BLOCK
        first, last = j0 // B, (j0 + n - 1) // B
        if last - first < self.KEPT_BLOCKS // 2:  # (longer spans: block by block, as they are read)
            self._compute_missing(first, self._ahead(first, last))
        if first == last:
            a = j0 - first * B
            return self._block(first)[a : a + n]
        out = np.empty((n, PIECE))
        for b in range(first, last + 1):
            lo, hi = max(j0, b * B), min(j0 + n, (b + 1) * B)
            out[lo - j0 : hi - j0] = self._block(b)[lo - b * B : hi - b * B]
        return out

    def _ahead(self, first: int, last: int) -> int:
        """The last block to compute with blocks first ... last: also the missing blocks
        after them, up to :data:`RUN_BLOCKS` in all and none past the last piece that sees
        the samples (the robot moves on: the next window reads them, and a run of blocks
        costs about one block's time)."""
        end = (self.n_samples - 1 + SPLINE_REACH + 2) // self.PIECE_BLOCK
        while last < end and last + 2 - first <= self.RUN_BLOCKS and last + 1 not in self._blocks:
            last += 1
        return last

    def _compute_missing(self, first: int, last: int) -> None:
        """Compute the blocks first ... last that are not kept, each run of consecutive ones
        in one go (the spline's taps cost per array operation, not per piece: a window
        that spans four new blocks costs about one block's time)."""
        blocks, B = self._blocks, self.PIECE_BLOCK
        b = first
        while b <= last:
            if b in blocks:
                b += 1
                continue
            e = b
            while e + 1 <= last and e + 1 not in blocks and e - b + 1 < self.RUN_BLOCKS:
                e += 1
            run = self._compute_pieces(b * B, (e - b + 1) * B)
            for k in range(b, e + 1):
                blocks.pop(k, None)
                blocks[k] = _frozen(run[(k - b) * B : (k - b + 1) * B].copy())[0]
            while len(blocks) > self.KEPT_BLOCKS:
                blocks.pop(next(iter(blocks)))
            b = e + 1

    def _block(self, b: int) -> np.ndarray:
        blocks = self._blocks
        if b in blocks:
            blocks[b] = blocks.pop(b)  # the most recent last
        else:
            blocks[b] = _frozen(self._compute_pieces(b * self.PIECE_BLOCK, self.PIECE_BLOCK))[0]
            while len(blocks) > self.KEPT_BLOCKS:
                blocks.pop(next(iter(blocks)))
        return blocks[b]

    def _compute_pieces(self, j0: int, n: int) -> np.ndarray:
        R = SPLINE_REACH
        h = self.samples(j0 - 2 - R, j0 + n + 3 + R)
        L = n + 5  # coefficients c_(j0-2) ... c_(j0+n+2)
        c, term = np.zeros(L), np.empty(L)
        taps = spline_taps()
        for k in range(2 * R + 1):  # tap by tap: each c_j is the same sum in every window
            c += np.multiply(taps[k], h[k : k + L], out=term)
        out = np.empty((n, PIECE))
        out[:, 0] = (j0 + np.arange(n)) * self.ds
        scale = 1.0
        alpha, term = np.empty(n), term[:n]
        for i in range(6):
            np.multiply(BETA5_SEGMENT[i, 0], c[0:n], out=alpha)
            for m in range(1, 6):
                alpha += np.multiply(BETA5_SEGMENT[i, m], c[m : m + n], out=term)
            np.divide(alpha, scale, out=out[:, 1 + i])
            scale *= self.ds
        return out

    def window(self, s: float, n: int, ahead: float = 0.5) -> RoadWindow:
        j = math.floor(s / self.ds)
        j0 = j - int(round(n * (1.0 - ahead)))
        grid = (j0 + np.arange(n + 1)) * self.ds
        pieces = self.pieces(j0, n)
        return RoadWindow(*_frozen(grid, pieces.ravel()), float(grid[0]), float(grid[-1]))

    def same_window(self, win: RoadWindow) -> RoadWindow:
        j0 = int(round(win.grid[0] / self.ds))
        grid = (j0 + np.arange(win.n + 1)) * self.ds
        if not np.array_equal(grid, win.grid):
            raise ValueError("a window of a road of another spacing")
        return RoadWindow(*_frozen(grid, self.pieces(j0, win.n).ravel()), win.lo, win.hi)

    def pieces_at(self, s: np.ndarray) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        j = np.floor(s / self.ds).astype(np.int64)
        out = np.empty((len(s), PIECE))
        if len(s) == 0:
            return out
        order = np.argsort(j, kind="stable")
        js = j[order]
        # runs of nearby pieces, each computed in one go
        cut = np.flatnonzero(np.diff(js) > 256) + 1
        for part in np.split(np.arange(len(js)), cut):
            lo, hi = js[part[0]], js[part[-1]] + 1
            for a in range(lo, hi, 1 << 16):
                b = min(a + (1 << 16), hi)
                sel = part[(js[part] >= a) & (js[part] < b)]
                if len(sel):
                    out[order[sel]] = self.pieces(int(a), int(b - a))[js[sel] - a]
        return out


def _arange_count(stop: float, step: float) -> int:
    """len(np.arange(0.0, stop, step)), without making it."""
    return max(int(math.ceil(stop / step)), 0)


class _BumpsSource:
    """The samples of a bumps road (:func:`bumps_road`), its bumps drawn in order as far as
    they are needed (and 256 more at a time); each sample is the sum, in the order of the
    bumps, of the bumps that cover it."""

    AHEAD = 256

    def __init__(self, spec: BumpsSpec, rng: np.random.Generator, ds: float):
        self.spec, self.rng, self.ds = spec, rng, ds
        self._starts, self._amps = np.zeros(64), np.zeros(64)
        self.count = 0
        """Bumps drawn so far."""
        self._next = spec.spacing_mean if spec.start is None else spec.start
        self._done = False

    @property
    def starts(self) -> np.ndarray:
        """Where the bumps drawn so far start [m]."""
        return self._starts[: self.count]

    @property
    def amps(self) -> np.ndarray:
        """Their heights [m]."""
        return self._amps[: self.count]

    def _draw_until(self, s: float) -> None:
        spec, rng = self.spec, self.rng
        want = self.count + self.AHEAD
        while not self._done and (self._next <= s or self.count < want):
            if not self._next + spec.width <= spec.length:
                self._done = True
                break
            if self.count == len(self._starts):
                self._starts = np.concatenate([self._starts, np.zeros(len(self._starts))])
                self._amps = np.concatenate([self._amps, np.zeros(len(self._amps))])
            self._starts[self.count] = self._next
            self._amps[self.count] = rng.normal(spec.amplitude_mean, spec.amplitude_std)
            self._next += max(rng.normal(spec.spacing_mean, spec.spacing_std), spec.width)
            self.count += 1

    def __call__(self, j_lo: int, j_hi: int) -> np.ndarray:
        spec, ds = self.spec, self.ds
        s_hi = (j_hi - 1) * ds
        if not self._done and self._next <= s_hi:
            self._draw_until(s_hi)
        starts, amps = self.starts, self.amps
        h = np.zeros(j_hi - j_lo)
        first = int(np.searchsorted(starts, j_lo * ds - spec.width, side="left"))
        last = int(np.searchsorted(starts, s_hi, side="right"))
        if last <= first:
            return h
        # every bump's candidate samples at once, bump after bump (what a loop over the bumps
        # computes, element for element), then added in the bumps' order (np.add.at adds in
        # the order given): the same sums as one bump at a time
        st, a = starts[first:last], amps[first:last]
        ja = np.maximum(j_lo, np.floor(st / ds).astype(np.int64) - 1)
        jb = np.minimum(j_hi, np.floor((st + spec.width) / ds).astype(np.int64) + 2)
        count = np.maximum(jb - ja, 0)
        bump = np.repeat(np.arange(len(st)), count)
        j = np.repeat(ja - np.cumsum(count) + count, count) + np.arange(int(count.sum()))
        sj = j * ds  # = np.arange(0.0, ..., ds)[j]
        sb = st[bump]
        inside = (sj >= sb) & (sj <= sb + spec.width)
        j, sj, sb, bump = j[inside], sj[inside], sb[inside], bump[inside]
        np.add.at(h, j - j_lo, a[bump] * 0.5 * (1.0 - np.cos(2.0 * np.pi * (sj - sb) / spec.width)))
        return h


def bumps_road(spec: BumpsSpec, rng: np.random.Generator) -> SampledRoad:
    """Raised-cosine bumps with heights ~ Normal(mean, std) and spacings ~ Normal(mean, std)
    (at least one bump width), sampled at a tenth of the width over [0, length], the
    samples read through their quintic spline. The bumps are drawn from ``rng`` in order
    (height, then the spacing to the next) as the robot reaches them: the road keeps the
    generator. The samples are those of the full table, to the bit, however far the road is
    made."""
    ds = spec.width / 10.0
    n = _arange_count(spec.length + 0.5 * ds, ds)
    return SampledRoad(ds, n, _BumpsSource(spec, rng, ds))


class _Iso8608Source:
    """The samples of an ISO 8608 road (:func:`iso8608_road`), in blocks of ``block``
    samples, each the sum of the harmonics evaluated at once by Bluestein's chirp-z
    transform (the harmonics are equally spaced in frequency, the samples in distance)."""

    CACHE = 4

    def __init__(self, spec: Iso8608Spec, rng: np.random.Generator, ds: float, n: int):
        gd0 = ISO8608_GD0[spec.road_class]
        n_lo, n_hi = 1.0 / spec.wavelength_max, 1.0 / spec.wavelength_min
        bins = max(int(round((n_hi - n_lo) * spec.length)), 1)
        edges = np.linspace(n_lo, n_hi, bins + 1)
        amp = np.sqrt(2.0 * gd0 * ISO8608_N0**2 * (1.0 / edges[:-1] - 1.0 / edges[1:]))
        phase = rng.uniform(0.0, 2.0 * np.pi, size=bins)
        self.C = amp * np.exp(1j * phase)
        self.ds, self.n = ds, n
        self.df = (n_hi - n_lo) / bins
        """Spacing of the harmonics' frequencies [cycles/m]; the first at n_lo + df / 2."""
        self.f0 = n_lo + 0.5 * self.df
        I = bins
        self.block = int(min(max(4096, 1 << int(math.ceil(math.log2(I)))), 1 << 20))
        self.nfft = 1 << int(math.ceil(math.log2(I + self.block - 1)))
        self.rate = self.df * ds  # cycles per (harmonic index x sample index)
        k = np.arange(max(I, self.block), dtype=np.float64)
        self.chirp = np.exp(1j * np.pi * np.mod(self.rate * (k * k), 2.0))  # exp(i pi rate k^2)
        b = np.zeros(self.nfft, dtype=complex)
        b[: self.block] = np.conj(self.chirp[: self.block])
        if I > 1:
            b[self.nfft - (I - 1) :] = np.conj(self.chirp[1:I])[::-1]
        self.bf = np.fft.fft(b)
        self._i = np.arange(I, dtype=np.int64)
        self._cache: dict[int, np.ndarray] = {}
        self.ref = 0.0
        self.ref = self._block(0)[0]  # the robot starts at h = 0
        self._cache[0] = self._cache[0] - self.ref

    def _block(self, b: int) -> np.ndarray:
        if b in self._cache:
            self._cache[b] = self._cache.pop(b)  # most recent last
            return self._cache[b]
        j0 = b * self.block
        I, B = len(self.C), self.block
        shift = np.exp(2j * np.pi * np.mod(self.rate * (self._i * j0).astype(np.float64), 1.0))
        a = np.zeros(self.nfft, dtype=complex)
        a[:I] = self.C * shift * self.chirp[:I]
        y = np.fft.ifft(np.fft.fft(a) * self.bf)[:B]
        m = np.arange(B)
        carrier = np.exp(2j * np.pi * np.mod(self.f0 * self.ds * (j0 + m), 1.0))
        h = (carrier * self.chirp[:B] * y).real - self.ref
        self._cache[b] = h
        while len(self._cache) > self.CACHE:
            self._cache.pop(next(iter(self._cache)))
        return h

    def __call__(self, j_lo: int, j_hi: int) -> np.ndarray:
        B = self.block
        parts = []
        for b in range(j_lo // B, (j_hi - 1) // B + 1):
            blk = self._block(b)
            parts.append(blk[max(j_lo - b * B, 0) : min(j_hi - b * B, B)])
        return np.concatenate(parts)


def iso8608_road(spec: Iso8608Spec, rng: np.random.Generator) -> SampledRoad:
    """A profile of the ISO 8608 class as a sum of harmonics with random phases,
    h(s) = sum_i A_i cos(2 pi n_i s + phi_i) - h(0). The band 1/wavelength_max ...
    1/wavelength_min is cut into bins of width 1/length; each harmonic sits at its bin's
    centre and carries the PSD's integral over the bin, A_i^2 / 2 = int Gd(n) dn with
    Gd(n) = Gd(n0) (n/n0)^-2, so that the profile's variance is the standard's. Sampled
    every ``step`` over [0, length] (in blocks, as far as the robot gets: Bluestein's
    transform, O((harmonics + samples) log) instead of harmonics x samples) and read
    through the samples' quintic spline."""
    ds = spec.step
    n = _arange_count(spec.length + 0.5 * ds, ds)
    return SampledRoad(ds, n, _Iso8608Source(spec, rng, ds, n))


def make_road(spec: RoadSpec, rng: np.random.Generator) -> Road:
    prof = spec.profile
    if isinstance(prof, BumpsSpec):
        return bumps_road(prof, rng)
    if isinstance(prof, Iso8608Spec):
        return iso8608_road(prof, rng)
    return TableRoad(prof.s, prof.h)


@frozen
class LoadChange:
    """A payload that lands on the platform at time t (Fig. 4b)."""

    time: float
    """t [s]."""
    robot: Robot
    """The robot with the payload on board (mass, centre of mass and inertia changed)."""
    mode: str = "continuous"
    """``continuous`` (velocities continuous) or ``drop`` (a plastic impact of a payload
    with no horizontal velocity: the generalized momentum along the motions the
    constraints allow is conserved)."""
    payload_mass: float = 0.0
    """[kg], for the report."""



def realise(dist: Disturbances | None, robot: Robot, seed: int | None):
    """Draw one realisation: (robot with the road's suspension, Road or None, LoadChange or
    None)."""
    if dist is None:
        return robot, None, None
    rng = np.random.default_rng(seed)
    road = None
    if dist.road is not None:
        robot = replace(robot, suspension_stiffness=dist.road.stiffness, suspension_damping=dist.road.damping)
        road = make_road(dist.road, rng)
    if dist.moving_payload is not None:
        mp = dist.moving_payload
        robot = replace(robot, moving_payload_mass=mp.mass, moving_payload_yaw_inertia=mp.yaw_inertia)
    change = None
    if dist.payload is not None:
        pl = dist.payload
        change = LoadChange(time=pl.time, robot=with_payload(robot, pl), mode=pl.mode, payload_mass=pl.mass)
    return robot, road, change


