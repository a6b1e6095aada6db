"""The peaks a run's summary records (:data:`PEAKS`): their largest magnitudes over every
row and when each is first reached (:class:`PeakTracker`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .reactions import ensemble_columns

PEAKS = (
    ("R12", "N", "|R12| = hypot(R12_x, R12_y): the wheels' force on the platform at A (eq. 19)"),
    ("M12", "N m", "|M12|: their moment about A (eq. 19)"),
    ("F_lat", "N", "|F_lat|: the ground's lateral force on the axle"),
    ("i1", "A", "|i1|: current of motor 1 (right)"),
    ("i2", "A", "|i2|: current of motor 2 (left)"),
)
"""The peaks ``summary.json`` records: key, unit, meaning."""


class PeakTracker:
    """The peak absolute values of :data:`PEAKS` over every step of a run, block by block,
    and the time each is first reached (non-finite values are skipped)."""

    def __init__(self):
        self.value = {key: math.nan for key, _, _ in PEAKS}
        self.t = {key: math.nan for key, _, _ in PEAKS}

    def add(self, traj: dict[str, np.ndarray], reac: dict[str, np.ndarray]) -> None:
        """Take the rows of a block: its trajectory and reaction columns."""
        self.add_series(traj["t"], {
            "R12": np.hypot(reac["R12_x"], reac["R12_y"]), "M12": reac["M12"],
            "F_lat": reac["F_lat"], "i1": traj["i1"], "i2": traj["i2"],
        })

    def add_block(self, sim: Any, block: SimulationResult) -> None:
        """Take every row of a block from its row vectors and states alone
        (:func:`gaussopt.simulation.reactions.ensemble_columns`: the numbers of :meth:`add`),
        without its full tables."""
        ens = ensemble_columns(sim, block)
        self.add_series(block.t, {"R12": ens["R12"], "M12": ens["M12"], "F_lat": ens["F_lat"],
                                  "i1": block.x[:, 10], "i2": block.x[:, 11]})

    def add_series(self, t: np.ndarray, series: dict[str, np.ndarray]) -> None:
        """Take rows at times ``t`` (n,) [s] with the values of :data:`PEAKS` (n,) each."""
        t = np.asarray(t)
        if t.size == 0:
            return
        for key, values in series.items():
            mag = np.abs(np.asarray(values, dtype=float))
            finite = np.isfinite(mag)
            if not finite.any():
                continue
            j = int(np.argmax(np.where(finite, mag, -np.inf)))
            self.offer(key, float(mag[j]), float(t[j]))

    def offer(self, key: str, value: float, t: float) -> None:
        """A finite magnitude of ``key`` at time t: kept if larger than the peak so far, or
        as large and earlier (so the order in which rows are offered does not matter)."""
        best = self.value[key]
        if math.isnan(best) or value > best or (value == best and t < self.t[key]):
            self.value[key], self.t[key] = value, t

    def merge(self, other: PeakTracker) -> None:
        """Take the peaks of another tracker (of other rows of the run)."""
        for key in self.value:
            if not math.isnan(other.value[key]):
                self.offer(key, other.value[key], other.t[key])

    def summary(self) -> dict[str, dict[str, Any]]:
        return {key: {"value": self.value[key], "t": self.t[key], "unit": unit, "meaning": meaning}
                for key, unit, meaning in PEAKS}
