"""Load spectra of a run's reactions, accumulated from its rows in blocks: the whole
computation behind ``spectra.csv``, ``range_mean.csv``, ``psd.csv`` and the damage-
equivalent loads, for any source of rows (a run as it steps, a folder's table read in
blocks).

:class:`LoadSpectra` takes the rows as mappings of columns (``t`` and the reactions'
source columns, :func:`source_columns`), leaves out the rows before ``spectra.from``, and
feeds each reaction's samples to its counter (:class:`gaussopt.fatigue.spectra.ReactionSpectrum`)
and its PSD (:class:`gaussopt.fatigue.psd.WelchStream`). Memory is bounded by a block,
one Welch segment per reaction, the counters' residues and the bins. :mod:`.psd` is
imported only by a :class:`LoadSpectra` that estimates PSDs.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..problem.specs import SpectraSpec
from .spectra import GATE_REL, Binned, ReactionSpectrum, chunk_bounds, exceedance, exponent_key

UNITS = {"M12": "N m", "M_fr1": "N m", "M_fr2": "N m", "Mw1": "N m", "Mw2": "N m"}
"""Units of the reactions that are not forces [N] (the others are)."""


class SpectraError(ValueError):
    """Settings that the rows contradict (a start after the end, no distance travelled
    for a reference distance): one line naming the key."""


def unit_of(reaction: str) -> str:
    return UNITS.get(reaction, "N")


def source_columns(reactions: Iterable[str]) -> tuple[str, ...]:
    """The table columns the reactions are made of (``R12`` from ``R12_x``, ``R12_y``)."""
    out: list[str] = []
    for r in reactions:
        for c in (("R12_x", "R12_y") if r == "R12" else (r,)):
            if c not in out:
                out.append(c)
    return tuple(out)


def missing_columns(reactions: Iterable[str], available: Iterable[str]) -> list[str]:
    have = set(available)
    return [c for c in ("t",) + source_columns(reactions) if c not in have]


def reaction_values(reaction: str, columns: Mapping[str, np.ndarray]) -> np.ndarray:
    """The reaction's samples from the table's columns [its unit] (``R12`` itself where
    the columns hold it, as an ensemble's do)."""
    if reaction == "R12" and "R12" not in columns:
        return np.hypot(np.asarray(columns["R12_x"], dtype=float), np.asarray(columns["R12_y"], dtype=float))
    return np.asarray(columns[reaction], dtype=float)


def rounding_gates(weight: float, reactions: Iterable[str]) -> dict[str, float]:
    """The hysteresis gate of each reaction for a robot of ``weight`` [N]:
    :data:`gaussopt.fatigue.spectra.GATE_REL` of the weight (times 1 m for a moment)."""
    return {r: GATE_REL * float(weight) for r in reactions}


class Travelled:
    """Distance travelled, the trapezoidal integral of |V| dt over the rows from ``start``
    on [m], fed (t, V) in blocks."""

    def __init__(self, start: float = 0.0) -> None:
        self.start = float(start)
        self.distance = 0.0
        self._last: tuple[float, float] | None = None

    def feed(self, t: np.ndarray, V: np.ndarray) -> None:
        t, V = np.asarray(t, dtype=float), np.abs(np.asarray(V, dtype=float))
        keep = t >= self.start
        t, V = t[keep], V[keep]
        if t.size == 0:
            return
        if self._last is not None:
            t, V = np.concatenate(([self._last[0]], t)), np.concatenate(([self._last[1]], V))
        self.distance += float(np.sum(0.5 * (V[1:] + V[:-1]) * np.diff(t)))
        self._last = (float(t[-1]), float(V[-1]))


@dataclass
class RunCounts:
    """What pooling an ensemble needs of one run's spectra (:meth:`SpectraResult.counts`):
    its DELs, its binned cycles as arrays, its damage sums by binade and its totals; small
    to send from a worker (no counter, no residue)."""

    spec: SpectraSpec
    reactions: tuple[str, ...]
    del_: dict[str, dict[str, float]]
    """REACTION -> exponent key -> DEL [the reaction's unit]."""
    rows: int
    t_first: float
    t_last: float
    reference_cycles: float
    distance: float | None
    cycles: dict[str, float]
    samples: dict[str, int]
    binned: dict[str, Binned] | None
    """REACTION -> its binned cycles; None once pooled (:meth:`without_counts`)."""
    damage: dict[str, list[dict[int, float]]] | None
    """REACTION -> per exponent (in the spec's order), sum n m^M by binade."""
    psd: dict[str, tuple[np.ndarray, np.ndarray]]
    """REACTION -> (frequency, psd) of those that have one (none in an ensemble's runs)."""

    def without_counts(self) -> "RunCounts":
        """The same without the binned cycles, damage sums and PSDs: the DELs and totals
        only (what a pooled run's outcome keeps)."""
        return replace(self, binned=None, damage=None, psd={})


@dataclass(frozen=True)
class RunDels:
    """What an ensemble keeps of a run once it has pooled it (:meth:`gaussopt.fatigue.PooledSpectra.kept`):
    its DELs as the ``runs.csv`` columns, under a kilobyte a run."""

    columns: tuple[str, ...]
    """``del_REACTION_mM``, one tuple shared by the runs."""
    values: np.ndarray
    """The DELs in the order of :attr:`columns` [the reactions' units]."""

    def run_columns(self) -> dict[str, float]:
        return dict(zip(self.columns, self.values.tolist()))


@dataclass
class SpectraResult:
    """The load spectra of a run's reactions (:meth:`LoadSpectra.finish`)."""

    spec: SpectraSpec
    reactions: tuple[str, ...]
    spectra: dict[str, ReactionSpectrum]
    psd: dict[str, tuple[np.ndarray, np.ndarray]]
    rows: int
    t_first: float
    t_last: float
    reference_cycles: float
    distance: float | None = None
    del_: dict[str, dict[str, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.del_ = {r: self.spectra[r].equivalent_loads(self.reference_cycles) for r in self.reactions}

    def counts(self) -> RunCounts:
        """What pooling needs of these spectra (:class:`RunCounts`)."""
        sp = self.spectra
        return RunCounts(
            self.spec, self.reactions, self.del_, self.rows, self.t_first, self.t_last, self.reference_cycles,
            self.distance, {r: sp[r].cycles for r in self.reactions}, {r: sp[r].samples for r in self.reactions},
            {r: sp[r].histogram.binned() for r in self.reactions},
            {r: [dict(d.by_binade) for d in sp[r].damage] for r in self.reactions},
            {r: fp for r, fp in self.psd.items() if fp[1].size})

    def damage_sums(self) -> dict[str, dict[str, float]]:
        """sum n_i S_i^M per reaction and exponent key [unit^M] (for pooling runs)."""
        return {r: {exponent_key(d.exponent): d.total() for d in self.spectra[r].damage} for r in self.reactions}

    def summary(self) -> dict[str, Any]:
        """The ``spectra`` block: ``del[REACTION][M]``, the cycles counted, the settings."""
        s = self.spec
        return {
            "del": self.del_,
            "cycles": {r: self.spectra[r].cycles for r in self.reactions},
            "units": {r: unit_of(r) for r in self.reactions},
            "rows": self.rows,
            "t_first": self.t_first,
            "t_last": self.t_last,
            "settings": {
                "reactions": list(self.reactions),
                "wohler_exponents": list(s.wohler_exponents),
                "reference_cycles": s.reference_cycles,
                "reference_distance": s.reference_distance,
                "bins": s.bins,
                "from": s.start,
            },
            "reference_cycles_used": self.reference_cycles,
            "distance_m": self.distance,
            "half_cycles": "counted as 0.5 (ASTM E1049-85, rainflow package)",
        }

    def spectra_columns(self) -> dict[str, Any]:
        """``spectra.csv``: ``reaction, range_low, range_high, cycles``, ``bins`` rows per
        reaction."""
        parts = [self.spectra[r].histogram.spectrum() for r in self.reactions]
        return {
            "reaction": [r for r, p in zip(self.reactions, parts) for _ in range(p[0].size)],
            "range_low": _cat(p[0] for p in parts),
            "range_high": _cat(p[1] for p in parts),
            "cycles": _cat(p[2] for p in parts),
        }

    def exceedance_columns(self) -> dict[str, Any]:
        """Cumulative exceedance per reaction: ``reaction, range_low, exceedance``."""
        parts = [self.spectra[r].histogram.spectrum() for r in self.reactions]
        return {
            "reaction": [r for r, p in zip(self.reactions, parts) for _ in range(p[0].size)],
            "range_low": _cat(p[0] for p in parts),
            "exceedance": _cat(exceedance(p[0], p[2]) for p in parts),
        }

    def range_mean_columns(self) -> dict[str, Any]:
        """``range_mean.csv``: the range-mean (Markov) matrix as a long table of its
        non-empty cells, ``reaction, range_low, range_high, mean_low, mean_high, cycles``."""
        parts = [self.spectra[r].histogram.range_mean() for r in self.reactions]
        out: dict[str, Any] = {"reaction": [r for r, p in zip(self.reactions, parts) for _ in range(p["cycles"].size)]}
        for key in ("range_low", "range_high", "mean_low", "mean_high", "cycles"):
            out[key] = _cat(p[key] for p in parts)
        return out

    def tables(self) -> dict[str, dict[str, Any]]:
        """The files' tables by name: ``spectra.csv``, ``range_mean.csv``, ``psd.csv``."""
        return {"spectra.csv": self.spectra_columns(), "range_mean.csv": self.range_mean_columns(),
                "psd.csv": self.psd_columns()}

    def psd_columns(self) -> dict[str, Any]:
        """``psd.csv``: ``reaction, frequency, psd`` [-, Hz, unit^2/Hz] (Welch)."""
        parts = [self.psd[r] for r in self.reactions]
        return {
            "reaction": [r for r, p in zip(self.reactions, parts) for _ in range(p[0].size)],
            "frequency": _cat(p[0] for p in parts),
            "psd": _cat(p[1] for p in parts),
        }


def _cat(arrays: Iterable[np.ndarray]) -> np.ndarray:
    arrays = list(arrays)
    return np.concatenate(arrays) if arrays else np.zeros(0)


class LoadSpectra:
    """The spectra of ``reactions`` under ``spec``, fed rows in blocks (:meth:`feed`),
    ended by :meth:`finish`.

    Parameters
    ----------
    spec : SpectraSpec
        The ``spectra`` settings (its ``reactions`` are resolved by the caller:
        :meth:`SpectraSpec.reactions_for`).
    reactions : sequence of str
        The reactions to count, in order.
    nperseg : int, optional
        Samples per Welch segment; by default :data:`gaussopt.fatigue.psd.NPERSEG`.
    gates : mapping of str to float, optional
        Hysteresis gates per reaction [its unit] (:func:`rounding_gates`): stretches of
        rounding left out before counting; none: every sample is counted.
    psd : bool
        Whether to estimate the PSDs (an ensemble's runs need only their counts: without,
        :attr:`SpectraResult.psd` holds empty arrays).
    """

    def __init__(self, spec: SpectraSpec, reactions: Sequence[str], nperseg: int | None = None, psd: bool = True,
                 gates: Mapping[str, float] | None = None) -> None:
        self.spec = spec
        self.reactions = tuple(reactions)
        self.with_psd = bool(psd)
        self.nperseg: int | None = None
        """Samples per Welch segment (None without PSDs)."""
        if self.with_psd:
            from .psd import NPERSEG, welch_function

            self.nperseg = NPERSEG if nperseg is None else int(nperseg)
            welch_function()  # imported now, before the first row (a signal then is the command's)
        gates = gates or {}
        self.spectra = {r: ReactionSpectrum(r, spec.wohler_exponents, spec.bins, float(gates.get(r, 0.0)))
                        for r in self.reactions}
        self.welch: Any = None
        """One :class:`gaussopt.fatigue.psd.WelchStream` for all the reactions (a row each), from
        the second row on (None before, and without PSDs)."""
        self._head: list[np.ndarray] = []
        self._t0: float | None = None
        self.rows = 0
        self.t_first = math.nan
        self.t_last = math.nan
        self.t_seen = math.nan
        """The last time of any row fed, counted or not [s]."""

    def feed(self, columns: Mapping[str, np.ndarray]) -> None:
        """Count a block of rows: ``columns`` holds ``t`` [s] and the source columns. Nothing
        of them is kept after the call (they may be views of a buffer that the caller
        reuses)."""
        t = np.asarray(columns["t"], dtype=float)
        if t.size == 0:
            return
        self.t_seen = float(t[-1])
        keep = t >= self.spec.start
        if not np.any(keep):
            return
        cut = slice(int(np.argmax(keep)), None) if not keep.all() else slice(None)
        t = t[cut]
        if self.rows == 0:
            self.t_first = float(t[0])
        self.rows += t.size
        self.t_last = float(t[-1])
        values = {r: reaction_values(r, columns)[cut] for r in self.reactions}
        block = np.stack(list(values.values()))  # (reactions, rows): one array call for all of them
        if not np.isfinite(block).all():
            for r, v in values.items():
                bad = ~np.isfinite(v)
                if np.any(bad):
                    raise SpectraError(f"spectra.reactions: {r}: expected finite values, got "
                                       f"{float(v[bad][0])!r} at t = {t[bad][0]:g} s")
        lo, hi = chunk_bounds(block) if any(s.gate > 0.0 for s in self.spectra.values()) else (None, None)
        for k, (r, v) in enumerate(values.items()):
            self.spectra[r].feed(v, None if lo is None else (lo[k], hi[k]))
        if self.with_psd:
            self._psd(t, values)

    def _psd(self, t: np.ndarray, values: dict[str, np.ndarray]) -> None:
        from .psd import WelchStream

        block = np.stack([values[r] for r in self.reactions])
        if self.welch is None:
            if self._t0 is None:
                self._t0 = float(t[0])
            self._head.append(block)
            later = t[t > self._t0]
            if later.size == 0:
                return
            self.welch = WelchStream(1.0 / (float(later[0]) - self._t0), self.nperseg)
            block = np.concatenate(self._head, axis=1)
            self._head = []
        self.welch.feed(block)

    def finish(self, distance: float | None = None) -> SpectraResult:
        """End the series and compute the results.

        Parameters
        ----------
        distance : float, optional
            Distance travelled over the counted rows [m] (:class:`Travelled`); needed
            with ``reference_distance``.

        Raises
        ------
        SpectraError
            If no row is at or after ``from``, or the reference distance meets no
            distance travelled.
        """
        spec = self.spec
        if self.rows == 0:
            end = "no rows" if math.isnan(self.t_seen) else f"t_end = {self.t_seen:g} s"
            raise SpectraError(f"spectra.from: expected a start time before the end of the run ({end}), "
                               f"got {spec.start!r}")
        if spec.reference_distance is not None:
            if distance is None or not distance > 0.0:
                raise SpectraError("spectra.reference_distance: expected a run that travels some distance "
                                   f"from t = {spec.start:g} s on, got {distance!r} m")
            n_ref = distance / spec.reference_distance
        else:
            n_ref = float(spec.reference_cycles)
        for s in self.spectra.values():
            s.finish()
        if self.welch is not None:
            f, p = self.welch.result()
            psd = {r: (f, p[k]) for k, r in enumerate(self.reactions)}
        else:
            psd = {r: (np.zeros(0), np.zeros(0)) for r in self.reactions}
        return SpectraResult(spec, self.reactions, self.spectra, psd, self.rows, self.t_first, self.t_last,
                             n_ref, distance)

