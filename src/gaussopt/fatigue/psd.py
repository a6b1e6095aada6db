"""Power spectral densities: Welch's method (:func:`scipy.signal.welch`) streamed in
blocks, and the realised road's displacement PSD in spatial frequency against its ISO 8608
class.

:class:`WelchStream` gives the same estimate as ``scipy.signal.welch`` of the whole series
(Hann window, half-overlapping segments of ``nperseg`` samples, each segment's mean
removed, one-sided density): it keeps at most one segment and a block, hands each run of
complete segments to ``welch`` and averages the segments' periodograms. Only the rounding
of that average differs from one call on the whole series.
"""

from __future__ import annotations

import numpy as np

from ..problem.specs import ISO8608_GD0, ISO8608_N0, BumpsSpec, Iso8608Spec, RoadSpec

NPERSEG = 1024
"""Samples per Welch segment (a series shorter than that is one segment of its length)."""
ISO8608_WAVINESS = 2.0
"""w of ISO 8608's Gd(n) = Gd(n0) (n / n0)^-w, the exponent the ISO 8608 roads are drawn
with (:data:`gaussopt.problem.specs.ISO8608_GD0` gives Gd(n0) per class)."""
ISO8608_CLASS_FACTOR = 2.0
"""A class spans Gd(n0) / 2 ... 2 Gd(n0) of its geometric mean (the classes' means are a
factor 4 apart)."""


def welch_function():
    """:func:`scipy.signal.welch`, imported on the first call: a process that estimates no
    PSD (an ensemble's worker, which only counts cycles) does not import ``scipy.signal``
    (about 1 s of CPU)."""
    from scipy import signal

    return signal.welch


class WelchStream:
    """Welch's PSD of a series, or of several series of one length (the rows of a 2-D
    block, one call to ``welch`` for all), fed in blocks along the last axis.

    Parameters
    ----------
    fs : float
        Sampling frequency [Hz] (or [cycles/m] for a profile along distance).
    nperseg : int
        Samples per segment; the segments overlap by half.
    """

    def __init__(self, fs: float, nperseg: int = NPERSEG) -> None:
        if not fs > 0.0:
            raise ValueError(f"sampling frequency: expected a positive number, got {fs!r}")
        self.fs = float(fs)
        self.nperseg = int(nperseg)
        self.step = self.nperseg - self.nperseg // 2
        self._buffer: np.ndarray | None = None
        self._sum: np.ndarray | None = None
        self.segments = 0
        self.frequency: np.ndarray | None = None

    def feed(self, values: np.ndarray) -> None:
        """Add samples: ``(n,)``, or ``(channels, n)`` with the same channels every time."""
        new = np.asarray(values, dtype=float)
        buf = new if self._buffer is None else np.concatenate((self._buffer, new), axis=-1)
        size = buf.shape[-1]
        if size >= self.nperseg:
            k = (size - self.nperseg) // self.step + 1
            used = (k - 1) * self.step + self.nperseg
            f, p = welch_function()(buf[..., :used], fs=self.fs, nperseg=self.nperseg, axis=-1)
            self.frequency = f
            self._sum = p * k if self._sum is None else self._sum + p * k
            self.segments += k
            buf = buf[..., k * self.step:]
        self._buffer = buf.copy()

    def result(self) -> tuple[np.ndarray, np.ndarray]:
        """(frequency, psd) [Hz, unit^2/Hz], psd ``(nf,)`` or ``(channels, nf)``; empty
        for a series of fewer than two samples."""
        if self.segments:
            return self.frequency, self._sum / self.segments
        if self._buffer is None or self._buffer.shape[-1] < 2:
            shape = () if self._buffer is None else self._buffer.shape[:-1]
            return np.zeros(0), np.zeros(shape + (0,))
        return welch_function()(self._buffer, fs=self.fs, nperseg=self._buffer.shape[-1], axis=-1)


def iso8608_psd(road_class: str, n: np.ndarray) -> np.ndarray:
    """Gd(n) = Gd(n0) (n / n0)^-w [m^3] of an ISO 8608 class, the class's geometric mean,
    at spatial frequencies n [cycles/m] (n > 0)."""
    return ISO8608_GD0[road_class] * (np.asarray(n, dtype=float) / ISO8608_N0) ** -ISO8608_WAVINESS


def iso8608_band(road_class: str, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The class's band (lower, upper) [m^3] at n [cycles/m]: its Gd(n) divided and
    multiplied by :data:`ISO8608_CLASS_FACTOR`."""
    mean = iso8608_psd(road_class, n)
    return mean / ISO8608_CLASS_FACTOR, mean * ISO8608_CLASS_FACTOR


class RoadProfile:
    """The realised road h(s) under the robot, sampled every ``step`` metres of distance
    travelled and fed to a :class:`WelchStream` in spatial frequency (fs = 1 / step).

    Rows come as blocks of (s, h) along the run; s is the distance along the road [m].
    Stretches where s does not increase beyond its largest value so far (standing still,
    reversing) add nothing: the profile is the road met for the first time. Between rows h
    is interpolated linearly."""

    def __init__(self, step: float, nperseg: int = 256) -> None:
        if not step > 0.0:
            raise ValueError(f"road step: expected a positive number, got {step!r}")
        self.step = float(step)
        self.welch = WelchStream(1.0 / self.step, nperseg)
        self._last: tuple[float, float] | None = None
        self._next = 0
        self._s0 = 0.0

    def feed(self, s: np.ndarray, h: np.ndarray) -> None:
        s, h = np.asarray(s, dtype=float), np.asarray(h, dtype=float)
        if s.size == 0:
            return
        if self._last is None:
            self._s0 = float(s[0])
            self._last = (float(s[0]) - 1.0, float(h[0]))
        s = np.concatenate(([self._last[0]], s))
        h = np.concatenate(([self._last[1]], h))
        ahead = s > np.maximum.accumulate(np.concatenate(([-np.inf], s[:-1])))
        s, h = s[ahead], h[ahead]
        top = int(np.floor((s[-1] - self._s0) / self.step))
        if top >= self._next:
            grid = self._s0 + self.step * np.arange(self._next, top + 1)
            self.welch.feed(np.interp(grid, s, h))
            self._next = top + 1
        self._last = (float(s[-1]), float(h[-1]))

    def result(self) -> tuple[np.ndarray, np.ndarray]:
        """(n, psd): spatial frequency [cycles/m] and the displacement PSD [m^3]."""
        return self.welch.result()


def road_psd_columns(n: np.ndarray, psd: np.ndarray, road_class: str | None = None) -> dict[str, np.ndarray]:
    """``road_psd.csv``: ``spatial_frequency`` [cycles/m], ``psd`` [m^3] and, for an ISO
    8608 class, ``class_low``, ``class_mean``, ``class_high`` [m^3] at the same n (NaN at
    n = 0)."""
    n, psd = np.asarray(n, dtype=float), np.asarray(psd, dtype=float)
    out = {"spatial_frequency": n, "psd": psd}
    if road_class is not None:
        with np.errstate(divide="ignore"):
            pos = np.where(n > 0.0, n, np.nan)
            lo, hi = iso8608_band(road_class, pos)
            out.update(class_low=lo, class_mean=iso8608_psd(road_class, pos), class_high=hi)
    return out


def road_step(road: RoadSpec) -> float:
    """The spacing [m] a road's PSD is sampled at: an ISO 8608 road's step, a bump's width
    / 10 (as the road is sampled), a table's finest spacing."""
    prof = road.profile
    if isinstance(prof, Iso8608Spec):
        return prof.step
    if isinstance(prof, BumpsSpec):
        return prof.width / 10.0
    return float(np.min(np.diff(np.asarray(prof.s, dtype=float))))


def road_class(road: RoadSpec | None) -> str | None:
    """The ISO 8608 class of a road (None for another road, or none)."""
    return road.profile.road_class if road is not None and isinstance(road.profile, Iso8608Spec) else None
