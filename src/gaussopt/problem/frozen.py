"""Frozen dataclasses that cost less to define: :func:`frozen`.

``dataclasses.dataclass(frozen=True)`` writes and compiles six methods for each class
(``__init__``, ``__repr__``, ``__eq__``, ``__hash__``, ``__setattr__``, ``__delattr__``): 1
to 2 ms a class, most of it the compiling, and the problem layer defines some thirty of
them at import. :func:`frozen` has dataclasses make the three that depend on the class's
signature and freezing (``__init__``, ``__setattr__``, ``__delattr__``) and gives the
class a ``__repr__``, ``__eq__`` and ``__hash__`` made from its field names, which return
what dataclass's own return: the same text, the same comparisons, the same hashes.
"""

from __future__ import annotations

import dataclasses
import reprlib
from typing import Any, TypeVar

__all__ = ["frozen"]

T = TypeVar("T", bound=type)


def _methods(shown: tuple[str, ...], compared: tuple[str, ...], hashed: tuple[str, ...]) -> dict[str, Any]:
    """``__repr__``, ``__eq__`` and ``__hash__`` over the named fields, as dataclass makes
    them: ``Name(a=1, b=2)`` (``...`` for an instance inside itself), equal when of the
    same class with equal field tuples (else ``NotImplemented``), the hash of the tuple."""

    @reprlib.recursive_repr(fillvalue="...")
    def __repr__(self) -> str:
        return f"{self.__class__.__qualname__}({', '.join(f'{n}={getattr(self, n)!r}' for n in shown)})"

    def __eq__(self, other: object) -> Any:
        if other.__class__ is self.__class__:
            return tuple(getattr(self, n) for n in compared) == tuple(getattr(other, n) for n in compared)
        return NotImplemented

    def __hash__(self) -> int:
        return hash(tuple(getattr(self, n) for n in hashed))

    return {"__repr__": __repr__, "__eq__": __eq__, "__hash__": __hash__}


def frozen(cls: T) -> T:
    """``cls`` as ``dataclasses.dataclass(frozen=True)`` makes it: the same fields,
    ``__init__``, freezing, ``__repr__``, equality and hash (see the module's text for
    what is made differently). A ``__repr__`` or ``__eq__`` the class defines itself is
    kept, as is an explicit ``__hash__``, as dataclass keeps them."""
    body = dict(cls.__dict__)
    own_hash = body.get("__hash__", dataclasses.MISSING)
    explicit_hash = not (own_hash is dataclasses.MISSING or (own_hash is None and "__eq__" in body))
    cls = dataclasses.dataclass(cls, frozen=True, repr=False, eq=False)
    fields = dataclasses.fields(cls)
    made = _methods(tuple(f.name for f in fields if f.repr), tuple(f.name for f in fields if f.compare),
                    tuple(f.name for f in fields if (f.compare if f.hash is None else f.hash)))
    for name, method in made.items():
        if name == "__hash__" and explicit_hash or name != "__hash__" and name in body:
            continue
        method.__qualname__ = f"{cls.__qualname__}.{name}"
        setattr(cls, name, method)
    return cls
