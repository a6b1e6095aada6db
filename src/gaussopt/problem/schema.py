"""The checks that problem files are validated with: every error is a :class:`ProblemError`
whose one-line message names the file, the key path and what was expected,

    "<file>: <key.path>: expected <what>, got <repr of what was found>"

The sections of a problem file (:mod:`gaussopt.problem.sections`) are written with these.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any


class ProblemError(ValueError):
    """A problem file is malformed: the message names the file, the key path and what was
    expected, on one line."""


MAX_MAGNITUDE = 1e9
"""Any number with a larger absolute value is rejected as implausible."""
MAX_STEPS = 1e8
"""duration / dt above this is rejected."""
MAX_FILE_BYTES = 10_000_000
"""Problem files larger than this are rejected before parsing."""

MAX_REPR = 80


def short_repr(value: Any) -> str:
    """A short one-line repr of a found value."""
    text = repr(value)
    text = text.replace("\n", "\\n").replace("\r", "\\r")
    if len(text) > MAX_REPR:
        text = text[: MAX_REPR - 3] + "..."
    return text


def one_line(text: str) -> str:
    """Guarantee a one-line message (reprs are already escaped; this is a safety net)."""
    return " ".join(str(text).splitlines())


def location(src: str, path: str) -> str:
    return f"{src}: {path}: " if path else f"{src}: "


def expected(src: str, path: str, what: str, got: Any) -> ProblemError:
    return ProblemError(one_line(f"{location(src, path)}expected {what}, got {short_repr(got)}"))


def missing(src: str, path: str, note: str = "") -> ProblemError:
    return ProblemError(one_line(f"{location(src, path)}missing required key{note}"))


def key_text(key: Any) -> str:
    if isinstance(key, str) and key and key.isprintable() and len(key) <= MAX_REPR:
        return key
    return short_repr(key)


def join(path: str, key: Any) -> str:
    return f"{path}.{key_text(key)}" if path else key_text(key)


def mapping(
    node: Any, src: str, path: str, required: tuple[str, ...], optional: tuple[str, ...] = ()
) -> dict[str, Any]:
    """Check that ``node`` is a mapping with only the allowed keys and all required ones
    (unknown keys are reported first: a misspelt key is both unknown and missing)."""
    if not isinstance(node, dict):
        raise expected(src, path, "a mapping", node)
    allowed = set(required) | set(optional)
    for key in node:
        if not isinstance(key, str) or key not in allowed:
            raise ProblemError(
                one_line(
                    f"{location(src, join(path, key))}unknown key "
                    f"(expected one of: {', '.join(sorted(allowed))})"
                )
            )
    for key in required:
        if key not in node:
            raise missing(src, join(path, key))
    return node




def number(value: Any, src: str, path: str, adjective: str = "", meaning: str = "") -> float:
    """A finite number of plausible magnitude (int accepted, bool rejected) as float.

    ``adjective`` ("positive", ...) and ``meaning`` ("m1 [kg]") only shape the message."""
    adj = f"{adjective} " if adjective else ""
    tail = f" ({meaning})" if meaning else ""
    what = f"a {adj}number{tail}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise expected(src, path, what, value)
    if isinstance(value, float) and not math.isfinite(value):
        raise expected(src, path, f"a finite {adj}number{tail}", value)
    if abs(value) > MAX_MAGNITUDE:
        raise expected(
            src, path, f"a number of plausible magnitude (|value| <= {MAX_MAGNITUDE:g}){tail}",
            value,
        )
    return float(value)


# ---- field specifications ------------------------------------------------------------
# kind: "positive" (> 0), "nonnegative" (>= 0) or "any" (finite).


@dataclass(frozen=True)
class Field:
    kind: str
    meaning: str
    """Symbol and unit, used in messages."""
    default: float | None = None
    """None: required."""


def check_field(value: Any, src: str, path: str, spec: Field) -> float:
    adjective = {"positive": "positive", "nonnegative": "non-negative", "any": ""}[spec.kind]
    x = number(value, src, path, adjective, spec.meaning)
    what = f"a {adjective} number ({spec.meaning})"
    if spec.kind == "positive" and not x > 0.0:
        raise expected(src, path, what, value)
    if spec.kind == "nonnegative" and not x >= 0.0:
        raise expected(src, path, what, value)
    return x


def fields(node: Any, src: str, path: str, spec: dict[str, Field]) -> dict[str, float]:
    """Validate a flat mapping of numbers against ``spec``; fill in defaults."""
    required = tuple(k for k, f in spec.items() if f.default is None)
    optional = tuple(k for k, f in spec.items() if f.default is not None)
    mapping(node, src, path, required, optional)
    out: dict[str, float] = {}
    for key, f in spec.items():
        if key in node:
            out[key] = check_field(node[key], src, join(path, key), f)
        else:
            out[key] = float(f.default)  # type: ignore[arg-type]
    return out


