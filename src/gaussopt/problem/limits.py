"""The bounds a problem file is read within: a YAML loader that counts what it composes and
refuses, before anything is expanded or built, a document whose aliases would expand it
past :data:`MAX_EXPANDED_NODES` nodes, one nested deeper than :data:`MAX_DEPTH` levels, an
anchor used inside itself, or an integer longer than :data:`MAX_INT_DIGITS` digits
(:class:`BoundedSafeLoader`). Each refusal is an :class:`InputTooLarge` with the line and
column where it was found.
"""

from __future__ import annotations

import re
from typing import Any

import yaml
from yaml.composer import Composer
from yaml.constructor import SafeConstructor
from yaml.events import AliasEvent
from yaml.resolver import Resolver

from .schema import short_repr

MAX_EXPANDED_NODES = 1_000_000
"""The most nodes a document may hold once every alias is expanded (a file under the size
cap holds fewer without aliases: a node takes at least two bytes)."""
MAX_DEPTH = 64
"""The deepest nesting of lists and mappings a document may have."""
MAX_INT_DIGITS = 4300
"""The longest integer a document may hold [digits]: Python's default limit of converting
text to an integer (a problem file's largest legal integer, a seed, has 19 digits; a
longer one up to this limit reaches the schema, whose message names its key)."""


class InputTooLarge(yaml.MarkedYAMLError):
    """A document exceeds one of the bounds of this module; ``problem`` says which and
    ``problem_mark`` where."""


class BoundedComposer:
    """A mixin for a :class:`yaml.SafeLoader` that counts the nodes of a document as it is
    composed, aliases counted as the nodes they stand for, and refuses past the bounds."""

    def compose_document(self) -> Any:
        self._expanded = 0
        self._sizes: dict[int, int] = {}
        self._depth = 0
        node = super().compose_document()  # type: ignore[misc]
        self._sizes = {}
        return node

    def _count(self, nodes: int, mark: Any) -> None:
        self._expanded += nodes
        if self._expanded > MAX_EXPANDED_NODES:
            raise InputTooLarge(None, None, f"expected at most {MAX_EXPANDED_NODES:,} values once the YAML "
                                "aliases are expanded, got more (aliases of aliases multiply)", mark)

    def compose_node(self, parent: Any, index: Any) -> Any:
        event = self.peek_event()  # type: ignore[attr-defined]
        if isinstance(event, AliasEvent):
            target = self.anchors.get(event.anchor)  # type: ignore[attr-defined]
            if target is not None:
                size = self._sizes.get(id(target))
                if size is None:
                    raise InputTooLarge(None, None, f"expected an alias of a finished node, got *{event.anchor} "
                                        "inside its own anchor (a recursive alias)", event.start_mark)
                self._count(size, event.start_mark)
            return super().compose_node(parent, index)  # type: ignore[misc]
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise InputTooLarge(None, None, f"expected at most {MAX_DEPTH} levels of nesting, got a structure "
                                "nested deeper", event.start_mark)
        start = self._expanded
        self._count(1, event.start_mark)
        node = super().compose_node(parent, index)  # type: ignore[misc]
        self._depth -= 1
        if getattr(event, "anchor", None) is not None:
            self._sizes[id(node)] = self._expanded - start
        return node


def construct_bounded_int(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> int:
    """The integer of a scalar node, refused (:class:`InputTooLarge`) when it has more than
    :data:`MAX_INT_DIGITS` digits, before Python converts it."""
    digits = sum(ch.isalnum() for ch in str(node.value)) - str(node.value).lower().startswith(("0x", "0b", "0o"))
    if digits > MAX_INT_DIGITS:
        raise InputTooLarge(None, None, f"expected an integer of at most {MAX_INT_DIGITS} digits, got one of "
                            f"{digits:,} digits", node.start_mark)
    return loader.construct_yaml_int(node)


if yaml.__with_libyaml__:
    from yaml.cyaml import CParser

    class BoundedSafeLoader(BoundedComposer, Composer, CParser, SafeConstructor, Resolver):
        """A safe YAML loader within the bounds of this module: libyaml's scanner and
        parser (about four times faster than PyYAML's), PyYAML's composer counting the
        nodes (:class:`BoundedComposer`), the safe constructor."""

        def __init__(self, stream: Any) -> None:
            CParser.__init__(self, stream)
            Composer.__init__(self)
            SafeConstructor.__init__(self)
            Resolver.__init__(self)

else:  # pragma: no cover - PyYAML built without libyaml

    class BoundedSafeLoader(BoundedComposer, yaml.SafeLoader):  # type: ignore[no-redef]
        """A safe YAML loader within the bounds of this module (PyYAML's own parser)."""


BoundedSafeLoader.add_constructor("tag:yaml.org,2002:int", construct_bounded_int)


class StrictSafeLoader(BoundedSafeLoader):
    """A safe YAML loader that also rejects duplicate keys in a mapping (plain safe_load
    silently keeps the last one, which would hide a mistyped file) and reads within the
    bounds of this module (aliases, nesting, integer length); ``1e-3`` is a number, as in
    YAML 1.2."""


def _construct_mapping_no_duplicates(loader: BoundedSafeLoader, node: yaml.MappingNode) -> Any:
    """A mapping whose keys are distinct (else a ConstructorError naming the second)."""
    seen: set[tuple[str, str]] = set()
    for key_node, _ in node.value:
        if isinstance(key_node, yaml.ScalarNode) and key_node.tag != "tag:yaml.org,2002:merge":
            ident = (key_node.tag, key_node.value)
            if ident in seen:
                raise yaml.constructor.ConstructorError(
                    "while constructing a mapping", node.start_mark,
                    f"found duplicate key {short_repr(key_node.value)}", key_node.start_mark,
                )
            seen.add(ident)
    return loader.construct_yaml_map(node)


StrictSafeLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping_no_duplicates
)


# YAML 1.1 reads "1e-3" (no dot) as a string; accept it as a number, as YAML 1.2 does.
StrictSafeLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)
