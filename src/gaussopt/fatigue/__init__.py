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

The names below are imported from their modules when first used (PEP 562): an ensemble's
worker, which counts cycles (:mod:`.counting`, :mod:`.loads`), does not load the pooling
(:mod:`.pool`, :mod:`.student`) nor the PSDs (:mod:`.psd`).
"""

from __future__ import annotations

_HOMES = {
    "Cycles": "counting", "RainflowCounter": "counting", "ReversalStream": "counting", "count_cycles": "counting",
    "LoadSpectra": "loads", "RunCounts": "loads", "RunDels": "loads", "SpectraError": "loads",
    "SpectraResult": "loads", "Travelled": "loads", "missing_columns": "loads", "reaction_values": "loads",
    "rounding_gates": "loads", "source_columns": "loads", "unit_of": "loads",
    "POOL_BATCH": "pool", "PooledSpectra": "pool", "del_distribution": "pool", "run_columns": "pool",
    "ISO8608_WAVINESS": "psd", "RoadProfile": "psd", "WelchStream": "psd", "iso8608_band": "psd",
    "iso8608_psd": "psd", "road_class": "psd", "road_psd_columns": "psd", "road_step": "psd",
    "Binned": "spectra", "DamageSum": "spectra", "RangeMeanHistogram": "spectra", "ReactionSpectrum": "spectra",
    "exceedance": "spectra", "exponent_key": "spectra",
}
"""Each public name and the module it comes from."""

__all__ = sorted(_HOMES)


def __getattr__(name: str):
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'gaussopt.fatigue' has no attribute {name!r}")
    if home == "counting":
        from . import counting as module
    elif home == "loads":
        from . import loads as module
    elif home == "pool":
        from . import pool as module
    elif home == "psd":
        from . import psd as module
    else:
        from . import spectra as module
    value = getattr(module, name)
    globals()[name] = value  # once found, an ordinary attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_HOMES))
