"""The ``spectra`` section of a problem file: load spectra of the constraint reactions
(which reactions, the Wöhler exponents, the reference of the damage-equivalent loads, the
range bins, the start of the counting).
"""

from __future__ import annotations

from typing import Any

from ..schema import ABSENT, Custom, Ctx, Integer, Number, Record, expected
from ..specs import SPECTRA_DEFAULT_EXPONENTS, SPECTRA_DEFAULT_REACTIONS, SPECTRA_REACTIONS, SpectraSpec

MAX_BINS = 4096
"""Most range bins (the range-mean matrix has up to bins x bins cells)."""


def parse_reactions(value: Any, src: str, path: str) -> tuple[str, ...]:
    """A non-empty list of distinct names of :data:`SPECTRA_REACTIONS`."""
    if not isinstance(value, list) or not value:
        raise expected(src, path, "a non-empty list of reactions (reactions.csv columns, R12)", value)
    for k, name in enumerate(value):
        if not isinstance(name, str) or name not in SPECTRA_REACTIONS:
            raise expected(src, f"{path}[{k}]", f"a reaction, one of: {', '.join(SPECTRA_REACTIONS)}", name)
        if name in value[:k]:
            raise expected(src, f"{path}[{k}]", "a reaction not named before", name)
    return tuple(value)


def parse_exponents(value: Any, src: str, path: str) -> tuple[float, ...]:
    """A non-empty list of distinct positive Wöhler exponents."""
    if not isinstance(value, list) or not value:
        raise expected(src, path, "a non-empty list of positive Wöhler exponents", value)
    out: list[float] = []
    for k, m in enumerate(value):
        x = Number("positive", "Wöhler exponent M").parse(m, src, f"{path}[{k}]")
        if x > 100.0:
            raise expected(src, f"{path}[{k}]", "a Wöhler exponent of at most 100", m)
        if x in out:
            raise expected(src, f"{path}[{k}]", "an exponent not named before", m)
        out.append(x)
    return tuple(out)


def _spectra(v: dict[str, Any], ctx: Ctx) -> SpectraSpec:
    cycles, distance = v["reference_cycles"], v["reference_distance"]
    if cycles is not None and distance is not None:
        raise ctx.expected("reference_distance", "either reference_cycles or reference_distance, not both")
    if cycles is None and distance is None:
        cycles = 1e6
    return SpectraSpec(reactions=v["reactions"], wohler_exponents=tuple(float(m) for m in v["wohler_exponents"]),
                       reference_cycles=cycles, reference_distance=distance, bins=v["bins"], start=v["from"])


SPECTRA = Record({
    "reactions": Custom(parse_fn=parse_reactions, default=ABSENT,
                        schema={"type": "array", "items": {"enum": list(SPECTRA_REACTIONS)}, "minItems": 1,
                                "uniqueItems": True},
                        doc="reactions.csv columns, and R12 = hypot(R12_x, R12_y) (default: "
                            f"{', '.join(SPECTRA_DEFAULT_REACTIONS)}; F_susp on a road, N_casters where there are casters)"),
    "wohler_exponents": Custom(parse_fn=parse_exponents, default=list(SPECTRA_DEFAULT_EXPONENTS),
                               schema={"type": "array", "items": {"type": "number", "exclusiveMinimum": 0, "maximum": 100},
                                       "minItems": 1},
                               doc="Wöhler (S-N) exponents M of the damage-equivalent loads"),
    "reference_cycles": Number("positive", "N_ref", ABSENT,
                               doc="reference cycle count N_ref of DEL = (sum n_i S_i^M / N_ref)^(1/M) (default 1e6)"),
    "reference_distance": Number("positive", "D [m]", ABSENT,
                                 doc="instead of reference_cycles: N_ref = distance travelled / D"),
    "bins": Integer(2, MAX_BINS, 64, what=f"an integer number of range bins in [2, {MAX_BINS}]",
                    doc="range bins of spectra.csv (and of each axis of range_mean.csv)"),
    "from": Number("nonnegative", "t [s]", 0.0, doc="start time: rows before it (the run-up) are left out"),
}, build=_spectra, default=ABSENT, doc="load spectra of the constraint reactions: rainflow counts (ASTM "
   "E1049-85), damage-equivalent loads, range-mean matrices and PSDs")


def check_spectra(parsed: dict[str, Any], src: str) -> None:
    """The spectra against the run: ``from`` before the end of a simulation of known
    duration (a run of unknown length is checked when it ends)."""
    spec, sim = parsed.get("spectra"), parsed.get("simulation")
    if spec is None or sim is None or sim.duration is None:
        return
    if not spec.start < sim.duration:
        raise expected(src, "spectra.from", f"a start time before the end of the run (duration = {sim.duration:g} s)",
                       spec.start)
