"""Load spectra of the constraint reactions: what sizing the axle, the platform-wheel
joints, the bearings and the caster mounts against fatigue needs.

- :mod:`.counting`: rainflow cycle counting after ASTM E1049-85 by the ``rainflow``
  package, streamed in blocks with the open residue carried over (half cycles count 0.5);
- :mod:`.spectra`: range spectra and range-mean matrices in bins of a doubling width,
  cumulative exceedance, damage sums and damage-equivalent loads from the unbinned ranges;
- :mod:`.psd`: Welch PSDs streamed in blocks, the road's PSD in spatial frequency, ISO 8608
  class bands;
- :mod:`.loads`: :class:`LoadSpectra`, all of it for a run's rows, and its tables;
- :mod:`.pool`: an ensemble's pooled spectra and the distribution of its runs' DELs.

This stage imports numpy, scipy, rainflow and the problem layer only.
"""

from .counting import Cycles, RainflowCounter, ReversalStream, count_cycles
from .loads import (
    LoadSpectra, RunCounts, RunDels, SpectraError, SpectraResult, Travelled, missing_columns, reaction_values,
    rounding_gates, source_columns, unit_of,
)
from .pool import POOL_BATCH, PooledSpectra, del_distribution, run_columns
from .psd import (
    ISO8608_WAVINESS, RoadProfile, WelchStream, iso8608_band, iso8608_psd, road_class, road_psd_columns, road_step,
)
from .spectra import Binned, DamageSum, RangeMeanHistogram, ReactionSpectrum, exceedance, exponent_key

__all__ = [
    "Binned", "Cycles", "DamageSum", "POOL_BATCH", "ISO8608_WAVINESS", "LoadSpectra", "PooledSpectra", "RainflowCounter", "RangeMeanHistogram",
    "ReactionSpectrum", "ReversalStream", "RoadProfile", "RunCounts", "RunDels", "SpectraError", "SpectraResult", "Travelled",
    "WelchStream", "count_cycles", "del_distribution", "exceedance", "exponent_key", "iso8608_band", "iso8608_psd",
    "missing_columns", "reaction_values", "road_class", "road_psd_columns", "road_step", "rounding_gates", "run_columns", "source_columns", "unit_of",
]
