"""The schema of problem files: a table of typed nodes that validates a parsed YAML file
and describes it as JSON Schema, from the same declarations.

Every error is a :class:`ProblemError` whose one-line message names the file, the key path
and what was expected::

    "<file>: <key.path>: expected <what>, got <repr of what was found>"
    "<file>: <key.path>: missing required key"
    "<file>: <key.path>: unknown key (expected one of: a, b, c)"

Why a schema of our own and not pydantic or jsonschema: the checks that matter here are
physical (a positive mass with its symbol and unit in the message, a centre of mass ahead
of the axle and behind the casters, a motor constant given directly or through eq. 15, a
voltage schedule whose times increase), and the messages must keep one line with the key
path. pydantic's errors are multi-line and its models would be a second copy of the spec
dataclasses; jsonschema validates types and ranges, not the cross-field rules, and its
messages name JSON pointers. A node here does both jobs: :meth:`Node.parse` validates and
builds the spec, :meth:`Node.json_schema` exports the same rules for editors (``gaussopt
schema``), with no new dependency.

The nodes: :class:`Number` (finite, of plausible magnitude, with a sign rule),
:class:`Integer`, :class:`Choice`, :class:`Text`, :class:`Seed`, :class:`Pair`,
:class:`Numbers`, :class:`Options`, :class:`Record` (a mapping of named nodes, built into
a spec by a function that may check across its fields), :class:`ListOf`, :class:`Variant`
(a mapping whose ``kind`` selects its record) and :class:`Custom` (a hand-written parse with
its JSON Schema, for the one section whose rules depend on each other too much for a table).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Mapping
from dataclasses import field
from typing import Any

from .frozen import frozen


class ProblemError(ValueError):
    """A problem file is malformed: the message names the file, the key path and what was
    expected, on one line."""


MAX_MAGNITUDE = 1e9
"""Any number with a larger absolute value is rejected as implausible."""
MAX_STEPS = 1e8
"""duration / dt above this is rejected."""
MAX_FILE_BYTES = 500_000
"""Problem files larger than this [bytes] are rejected before parsing: the largest file
this admits (16,000 voltage knots) validates in about a second."""

MAX_REPR = 80


# ---- messages -----------------------------------------------------------------------------


def short_repr(value: Any) -> str:
    """A short one-line repr of a found value: its first :data:`MAX_REPR` characters.

    The work is bounded by :data:`MAX_REPR`, not by the value's size: only a prefix of a
    long string, list or mapping is formatted; numpy numbers read as Python's (``2.99``, not
    ``np.float64(2.99)``); an integer of more than 40 digits is described by its number of
    digits; other objects by their type."""
    text = bounded_repr(value, MAX_REPR + 1)
    text = text.replace("\n", "\\n").replace("\r", "\\r")
    if len(text) > MAX_REPR:
        text = text[: MAX_REPR - 3] + "..."
    return text


_PLAIN_INT_DIGITS = 40


def _int_text(value: int) -> str:
    """``repr(value)``, or ``an integer of N digits`` past :data:`_PLAIN_INT_DIGITS` digits."""
    bits = abs(value).bit_length()
    if bits <= 3 * _PLAIN_INT_DIGITS:
        return repr(value)
    digits = int((bits - 1) * math.log10(2)) + 1
    if bits <= 1_000_000:
        digits += abs(value) >= 10 ** digits
        return f"an integer of {digits} digits"
    return f"an integer of about {digits} digits"


def bounded_repr(value: Any, limit: int, depth: int = 0) -> str:
    """``repr(value)`` for built-in data, cut soon after ``limit`` characters (what follows
    is not formatted); see :func:`short_repr`."""
    import datetime

    import numpy as np

    if limit <= 0 or depth > limit:
        return "..."
    if value is None or isinstance(value, (bool, np.bool_)):
        return repr(bool(value) if isinstance(value, np.bool_) else value)
    if isinstance(value, (int, np.integer)):
        return _int_text(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, (str, bytes)):
        return repr(value[: limit + 2])
    if isinstance(value, (list, tuple, dict, set, frozenset)):
        return _bounded_container(value, limit, depth)
    if isinstance(value, np.ndarray):  # its first items, as a list
        return _bounded_container(value.ravel()[: limit + 1].tolist(), limit, depth)
    if isinstance(value, (datetime.date, datetime.time, _Marker, complex)):
        return repr(value)[: limit + 2]
    return f"<{type(value).__name__}>"


def _bounded_container(value: Any, limit: int, depth: int) -> str:
    """The bounded repr of a list, tuple, dict or set (see :func:`bounded_repr`)."""
    if isinstance(value, dict):
        opening, closing = "{", "}"
    elif isinstance(value, list):
        opening, closing = "[", "]"
    elif isinstance(value, tuple):
        opening, closing = "(", ",)" if len(value) == 1 else ")"
    else:
        opening, closing = ("{", "}") if value else (f"{type(value).__name__}(", ")")
    parts, used = [opening], len(opening)
    items = iter(value.items()) if isinstance(value, dict) else iter(value)
    for k, item in enumerate(items):
        if used > limit:
            parts.append("...")
            break
        text = (f"{bounded_repr(item[0], limit - used, depth + 1)}: "
                f"{bounded_repr(item[1], limit - used, depth + 1)}" if isinstance(value, dict)
                else bounded_repr(item, limit - used, depth + 1))
        parts.append((", " if k else "") + text)
        used += len(parts[-1])
    parts.append(closing)
    return "".join(parts)


def one_line(text: str) -> str:
    """Guarantee a one-line message (reprs are already escaped; this is a safety net)."""
    return " ".join(str(text).splitlines())


def location(src: str, path: str) -> str:
    return f"{src}: {path}: " if path else f"{src}: "


def expected(src: str, path: str, what: str, got: Any) -> ProblemError:
    """``<src>: <path>: expected <what>, got <got>``."""
    return ProblemError(one_line(f"{location(src, path)}expected {what}, got {short_repr(got)}"))


def missing(src: str, path: str, note: str = "") -> ProblemError:
    """``<src>: <path>: missing required key<note>``."""
    return ProblemError(one_line(f"{location(src, path)}missing required key{note}"))


def key_text(key: Any) -> str:
    if isinstance(key, str) and key and key.isprintable() and len(key) <= MAX_REPR:
        return key
    return short_repr(key)


def join(path: str, key: Any) -> str:
    """The key path of ``key`` under ``path`` (``robot.platform`` + ``mass``)."""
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


# ---- nodes -----------------------------------------------------------------------------


class _Marker:
    def __init__(self, name: str):
        self.name = name

    def __repr__(self) -> str:
        return self.name


ABSENT = _Marker("ABSENT")
"""Default of an optional key that has no value when it is left out (the spec gets None)."""
EMPTY = _Marker("EMPTY")
"""Default of an optional :class:`Record` whose keys all have defaults: left out, it is
parsed as ``{}``."""


@frozen
class Ctx:
    """Where a record is being built: the file, its key path and the raw mapping (for the
    messages of the checks across its fields)."""

    src: str
    path: str
    node: Mapping[str, Any]

    def at(self, key: str) -> str:
        return join(self.path, key)

    def expected(self, key: str, what: str, got: Any = None) -> ProblemError:
        """An error at ``key`` of this record (``got`` defaults to its raw value)."""
        return expected(self.src, self.at(key) if key else self.path, what,
                        self.node.get(key) if got is None and key else got)


class Node:
    """A node of the schema. ``default`` is None for a required key, :data:`ABSENT` for an
    optional key without a value, or the value an absent key takes."""

    default: Any = None
    doc: str = ""

    @property
    def required(self) -> bool:
        return self.default is None

    def parse(self, value: Any, src: str, path: str) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    def absent(self) -> Any:
        """The value of this key when it is left out (it is optional)."""
        return None if self.default is ABSENT else self.default

    def json_schema(self) -> dict[str, Any]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _described(self, schema: dict[str, Any], default: Any = None) -> dict[str, Any]:
        if self.doc:
            schema["description"] = self.doc
        value = self.default if default is None else default
        if value is not None and not isinstance(value, _Marker):
            schema["default"] = value
        return schema


_ADJECTIVE = {"positive": "positive", "nonnegative": "non-negative", "any": ""}


@frozen
class Number(Node):
    """A finite number of plausible magnitude (``|x| <= MAX_MAGNITUDE``): ``kind`` is
    ``positive`` (> 0), ``nonnegative`` (>= 0) or ``any``; ``meaning`` is the symbol and unit
    the messages show (``"m1 [kg]"``)."""

    kind: str = "any"
    meaning: str = ""
    default: Any = None
    doc: str = ""

    def parse(self, value: Any, src: str, path: str) -> float:
        adjective = _ADJECTIVE[self.kind]
        x = number(value, src, path, adjective, self.meaning)
        tail = f" ({self.meaning})" if self.meaning else ""
        what = f"a {adjective} number{tail}"
        if self.kind == "positive" and not x > 0.0:
            raise expected(src, path, what, value)
        if self.kind == "nonnegative" and not x >= 0.0:
            raise expected(src, path, what, value)
        if x != 0.0 and abs(x) < sys.float_info.min:  # a subnormal: 1/x overflows
            raise expected(src, path, f"a number of plausible magnitude (0 or |value| >= "
                           f"{sys.float_info.min:.3g}){tail}", value)
        return x

    def absent(self) -> Any:
        return float(self.default) if isinstance(self.default, (int, float)) else super().absent()

    def json_schema(self) -> dict[str, Any]:
        s: dict[str, Any] = {"type": "number", "maximum": MAX_MAGNITUDE}
        if self.kind == "positive":
            s["exclusiveMinimum"] = 0
        elif self.kind == "nonnegative":
            s["minimum"] = 0
        else:
            s["minimum"] = -MAX_MAGNITUDE
        if self.meaning and not self.doc:
            s["description"] = self.meaning
        elif self.doc:
            s["description"] = f"{self.doc} ({self.meaning})" if self.meaning else self.doc
        if isinstance(self.default, (int, float)):
            s["default"] = self.default
        return s


Field = Number
"""The name the flat number tables of :func:`fields` use."""


def check_field(value: Any, src: str, path: str, spec: Number) -> float:
    """``spec.parse(value, src, path)``."""
    return spec.parse(value, src, path)


def fields(node: Any, src: str, path: str, spec: dict[str, Number]) -> dict[str, float]:
    """Validate a flat mapping of numbers against ``spec``; fill in defaults."""
    required = tuple(k for k, f in spec.items() if f.required)
    optional = tuple(k for k, f in spec.items() if not f.required)
    mapping(node, src, path, required, optional)
    return {key: f.parse(node[key], src, join(path, key)) if key in node else f.absent()
            for key, f in spec.items()}


@frozen
class Integer(Node):
    """An integer in [lo, hi] (bool rejected)."""

    lo: int = 0
    hi: int = 2**31
    default: Any = None
    doc: str = ""
    what: str = ""
    """The message's description (default: ``an integer in [lo, hi]``)."""

    def parse(self, value: Any, src: str, path: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or not self.lo <= value <= self.hi:
            raise expected(src, path, self.what or f"an integer in [{self.lo}, {self.hi}]", value)
        return int(value)

    def json_schema(self) -> dict[str, Any]:
        return self._described({"type": "integer", "minimum": self.lo, "maximum": self.hi})


@frozen
class Seed(Integer):
    """A non-negative integer seed of the random disturbances."""

    lo: int = 0
    hi: int = 2**63 - 1
    what: str = "a non-negative integer seed"


@frozen
class Choice(Node):
    """One of a few strings."""

    options: tuple[str, ...] = ()
    default: Any = None
    doc: str = ""
    what: str = ""
    """The message's description (default: ``one of: a, b, c``)."""

    def parse(self, value: Any, src: str, path: str) -> str:
        if not isinstance(value, str) or value not in self.options:
            raise expected(src, path, self.what or f"one of: {', '.join(self.options)}", value)
        return value

    def json_schema(self) -> dict[str, Any]:
        return self._described({"type": "string", "enum": list(self.options)})


@frozen
class Text(Node):
    """A non-empty one-line string (stripped)."""

    default: Any = None
    doc: str = ""

    def parse(self, value: Any, src: str, path: str) -> str:
        if not isinstance(value, str) or not value.strip() or not value.isprintable():
            raise expected(src, path, "a non-empty one-line string", value)
        return value.strip()

    def json_schema(self) -> dict[str, Any]:
        return self._described({"type": "string", "minLength": 1, "pattern": "\\S"})


@frozen
class Pair(Node):
    """A list of two finite numbers, e.g. a point ``[x1, y1]``."""

    what: str = "[x1, y1] in the platform frame [m]"
    meaning: str = "[m]"
    default: Any = None
    doc: str = ""

    def parse(self, value: Any, src: str, path: str) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            raise expected(src, path, self.what, value)
        return tuple(number(c, src, f"{path}[{k}]", "", self.meaning) for k, c in enumerate(value))

    def json_schema(self) -> dict[str, Any]:
        s = {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}
        return self._described(s, list(self.default) if isinstance(self.default, tuple) else None)


@frozen
class Numbers(Node):
    """A list of at least ``min_len`` finite numbers."""

    meaning: str = ""
    min_len: int = 2
    default: Any = None
    doc: str = ""

    def parse(self, value: Any, src: str, path: str) -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) < self.min_len:
            raise expected(src, path, f"a list of at least two numbers ({self.meaning})", value)
        return tuple(number(v, src, f"{path}[{k}]", "", self.meaning) for k, v in enumerate(value))

    def json_schema(self) -> dict[str, Any]:
        return self._described({"type": "array", "items": {"type": "number"}, "minItems": self.min_len})


@frozen
class Options(Node):
    """A free mapping of option names to numbers or strings, passed on as it is (IPOPT's
    options)."""

    what: str = "a number or a string (an IPOPT option)"
    default: Any = field(default_factory=dict)
    doc: str = ""

    def parse(self, value: Any, src: str, path: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise expected(src, path, "a mapping", value)
        out: dict[str, Any] = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise expected(src, join(path, k), "an option name (a string)", k)
            if isinstance(v, bool) or not isinstance(v, (int, float, str)):
                raise expected(src, join(path, k), self.what, v)
            out[k] = v
        return out

    def absent(self) -> Any:
        return {}

    def json_schema(self) -> dict[str, Any]:
        return self._described({"type": "object", "additionalProperties": {"type": ["number", "string"]}}, {})


Build = Callable[[dict[str, Any], Ctx], Any]


@frozen
class Record(Node):
    """A mapping of named nodes. Parsed in the order of ``fields``: unknown keys first, then
    missing required ones, then each value; ``build(values, ctx)`` turns the values into
    the spec and may check across them (raising through ``ctx.expected``). Without
    ``build`` the values are returned as a dict."""

    fields: dict[str, Node] = field(default_factory=dict)
    build: Build | None = None
    default: Any = None
    doc: str = ""

    def parse(self, value: Any, src: str, path: str) -> Any:
        required = tuple(k for k, f in self.fields.items() if f.required)
        optional = tuple(k for k, f in self.fields.items() if not f.required)
        mapping(value, src, path, required, optional)
        values = {k: f.parse(value[k], src, join(path, k)) if k in value else f.absent()
                  for k, f in self.fields.items()}
        return values if self.build is None else self.build(values, Ctx(src, path, value))

    def absent(self) -> Any:
        if self.default is EMPTY:
            return self.parse({}, "", "")
        return super().absent()

    def json_schema(self) -> dict[str, Any]:
        s: dict[str, Any] = {
            "type": "object",
            "properties": {k: f.json_schema() for k, f in self.fields.items()},
            "additionalProperties": False,
        }
        req = [k for k, f in self.fields.items() if f.required]
        if req:
            s["required"] = req
        return self._described(s, {} if self.default is EMPTY else None)


@frozen
class ListOf(Node):
    """A non-empty list of items, built by ``build(items, ctx)`` (``ctx.node`` is the list)."""

    item: Node = field(default_factory=Node)
    what: str = "a non-empty list"
    build: Callable[[list[Any], Ctx], Any] | None = None
    default: Any = None
    doc: str = ""

    def parse(self, value: Any, src: str, path: str) -> Any:
        if not isinstance(value, list) or not value:
            raise expected(src, path, self.what, value)
        items = [self.item.parse(v, src, f"{path}[{k}]") for k, v in enumerate(value)]
        return items if self.build is None else self.build(items, Ctx(src, path, value))

    def json_schema(self) -> dict[str, Any]:
        return self._described({"type": "array", "items": self.item.json_schema(), "minItems": 1})


@frozen
class Variant(Node):
    """A mapping whose ``key`` (``kind``) selects the record that validates it. Each
    variant's record lists ``key`` among its fields. ``infer(node)`` may name the kind when
    the key is left out."""

    key: str = "kind"
    variants: dict[str, Record] = field(default_factory=dict)
    what: str = ""
    """How the kinds read in a message (default: ``one of: a, b``)."""
    missing_note: str = ""
    infer: Callable[[dict[str, Any]], str | None] | None = None
    infer_schema: tuple[str, dict[str, Any]] | None = None
    """(kind, JSON Schema condition) that :attr:`infer` stands for in the export: a mapping
    without the key that satisfies the condition is of that kind."""
    default: Any = None
    doc: str = ""

    def kind_of(self, value: Any, src: str, path: str) -> str:
        if not isinstance(value, dict):
            raise expected(src, path, "a mapping", value)
        kind = value.get(self.key)
        if kind is None and self.key not in value and self.infer is not None:
            kind = self.infer(value)
        if kind is None and self.key not in value:
            raise missing(src, join(path, self.key), self.missing_note)
        if not isinstance(kind, str) or kind not in self.variants:
            raise expected(src, join(path, self.key), self.what or f"one of: {', '.join(self.variants)}", kind)
        return kind

    def parse(self, value: Any, src: str, path: str) -> Any:
        return self.variants[self.kind_of(value, src, path)].parse(value, src, path)

    def json_schema(self) -> dict[str, Any]:
        branches = []
        for kind, rec in self.variants.items():
            sub = rec.json_schema()
            sub.pop("description", None)
            cond: dict[str, Any] = {"properties": {self.key: {"const": kind}}, "required": [self.key]}
            if self.infer_schema is not None and self.infer_schema[0] == kind:
                cond = {"anyOf": [cond, {"not": {"required": [self.key]}, **self.infer_schema[1]}]}
            branches.append({"if": cond, "then": sub})
        s: dict[str, Any] = {
            "type": "object",
            "properties": {self.key: {"enum": list(self.variants)}},
            "allOf": branches,
        }
        if self.infer_schema is None:
            s["required"] = [self.key]
        else:  # the key, or what stands for it
            s["anyOf"] = [{"required": [self.key]}, self.infer_schema[1]]
        return self._described(s)


@frozen
class Custom(Node):
    """A node with a hand-written ``parse_fn(value, src, path)`` and the JSON Schema that
    describes what it accepts."""

    parse_fn: Callable[[Any, str, str], Any] | None = None
    schema: dict[str, Any] = field(default_factory=dict)
    default: Any = None
    doc: str = ""

    def parse(self, value: Any, src: str, path: str) -> Any:
        return self.parse_fn(value, src, path)

    def json_schema(self) -> dict[str, Any]:
        return self._described(dict(self.schema))
