"""Frozen dataclasses that cost less to define: :func:`frozen`.

``dataclasses.dataclass(frozen=True)`` writes the source of six methods for each class
(``__init__``, ``__repr__``, ``__eq__``, ``__hash__``, ``__setattr__``, ``__delattr__``) and
compiles it: about 1 ms a class, and the problem layer defines some thirty of them at
import. :func:`frozen` has dataclasses collect the fields and compile nothing, and gives
the class methods made from its fields' names, defaults and factories, which do what
dataclass's own do: the same signature, arguments and errors, freezing (and
``__post_init__``), text, comparisons and hashes.
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
import reprlib
from typing import Any, Callable, TypeVar

__all__ = ["frozen"]

T = TypeVar("T", bound=type)

_THAWED: dict[type, Any] = {}
"""Each class made by :func:`frozen`: its ``__dataclass_params__`` as dataclasses made them
(``frozen=False``: no freezing methods compiled); the class itself carries a copy with
``frozen=True``."""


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


def _plural(names: list[str]) -> str:
    """``'a'``, ``'a' and 'b'``, ``'a', 'b', and 'c'`` (Python's own wording)."""
    quoted = [repr(n) for n in names]
    if len(quoted) < 3:
        return " and ".join(quoted)
    return ", ".join(quoted[:-1]) + ", and " + quoted[-1]


def _init(cls: type, fields: tuple[dataclasses.Field, ...]) -> Callable[..., None]:
    """The ``__init__`` that dataclass writes for a frozen class: the fields in order as
    positional-or-keyword parameters, their defaults and default factories, each value set
    through ``object.__setattr__``, then ``__post_init__`` if the class has one."""
    names = tuple(f.name for f in fields)
    position = {n: k for k, n in enumerate(names)}
    defaults = {f.name: f.default for f in fields if f.default is not dataclasses.MISSING}
    factories = {f.name: f.default_factory for f in fields if f.default_factory is not dataclasses.MISSING}
    post_init = hasattr(cls, "__post_init__")
    setter = object.__setattr__
    n = len(names)
    where = f"{cls.__qualname__}.__init__()"
    required = sum(1 for name in names if name not in defaults and name not in factories)
    takes = f"from {required + 1} to {n + 1} positional arguments" if required < n else \
        f"{n + 1} positional argument{'s' if n else ''}"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        given = len(args)
        if given > n:
            raise TypeError(f"{where} takes {takes} but {given + 1} were given")
        for name, value in zip(names, args):
            setter(self, name, value)
        for name, value in kwargs.items():
            k = position.get(name)
            if k is None:
                raise TypeError(f"{where} got an unexpected keyword argument {name!r}")
            if k < given:
                raise TypeError(f"{where} got multiple values for argument {name!r}")
            setter(self, name, value)
        if given + len(kwargs) < n:
            missing = []
            for name in names[given:]:
                if name in kwargs:
                    continue
                if name in defaults:
                    setter(self, name, defaults[name])
                elif name in factories:
                    setter(self, name, factories[name]())
                else:
                    missing.append(name)
            if missing:
                raise TypeError(f"{where} missing {len(missing)} required positional argument"
                                f"{'s' if len(missing) > 1 else ''}: {_plural(missing)}")
        if post_init:
            self.__post_init__()

    P = inspect.Parameter
    params = [P("self", P.POSITIONAL_OR_KEYWORD)]
    for f in fields:
        default = f.default if f.default is not dataclasses.MISSING else (
            dataclasses._HAS_DEFAULT_FACTORY if f.default_factory is not dataclasses.MISSING else P.empty)
        params.append(P(f.name, P.POSITIONAL_OR_KEYWORD, default=default, annotation=f.type))
    __init__.__signature__ = inspect.Signature(params, return_annotation=None)  # type: ignore[attr-defined]
    return __init__


def _freezing(cls: type, names: frozenset[str]) -> dict[str, Any]:
    """``__setattr__`` and ``__delattr__`` as dataclass writes them for a frozen class: a
    field, or any attribute of an instance of the class itself, cannot be set or deleted
    (:class:`dataclasses.FrozenInstanceError`)."""

    def __setattr__(self, name: str, value: Any) -> None:
        if type(self) is cls or name in names:
            raise dataclasses.FrozenInstanceError(f"cannot assign to field {name!r}")
        super(cls, self).__setattr__(name, value)

    def __delattr__(self, name: str) -> None:
        if type(self) is cls or name in names:
            raise dataclasses.FrozenInstanceError(f"cannot delete field {name!r}")
        super(cls, self).__delattr__(name)

    return {"__setattr__": __setattr__, "__delattr__": __delattr__}


def frozen(cls: T) -> T:
    """``cls`` as ``dataclasses.dataclass(frozen=True)`` makes it: the same fields,
    ``__init__`` (and its signature), freezing, ``__repr__``, equality and hash, and
    ``__dataclass_params__.frozen``. A ``__repr__`` or ``__eq__`` the class defines itself
    is kept, as is an explicit ``__hash__``, as dataclass keeps them. Only fields that
    are ``__init__`` parameters (no ``init=False``, ``kw_only`` or ``InitVar``) are
    supported."""
    body = dict(cls.__dict__)
    own_hash = body.get("__hash__", dataclasses.MISSING)
    explicit_hash = not (own_hash is dataclasses.MISSING or (own_hash is None and "__eq__" in body))
    undocumented = not cls.__dict__.get("__doc__")
    if undocumented:  # (dataclass would read the signature of object.__init__ here: slow, and not ours)
        cls.__doc__ = "-"
    bases = [b for b in cls.__mro__[1:] if b in _THAWED]
    shown = {b: b.__dataclass_params__ for b in bases}
    try:  # dataclasses refuses a non-frozen class on a frozen base: show it the bases as made
        for b in bases:
            b.__dataclass_params__ = _THAWED[b]
        cls = dataclasses.dataclass(cls, init=False, repr=False, eq=False)
    finally:
        for b, params in shown.items():
            b.__dataclass_params__ = params
    fields = dataclasses.fields(cls)
    for f in fields:
        if not f.init or f.kw_only is True:
            raise TypeError(f"frozen: {cls.__qualname__}.{f.name}: only fields that are positional __init__ "
                            "parameters are supported")
    made = _methods(tuple(f.name for f in fields if f.repr), tuple(f.name for f in fields if f.compare),
                    tuple(f.name for f in fields if (f.compare if f.hash is None else f.hash)))
    made.update(_freezing(cls, frozenset(f.name for f in fields)))
    made["__init__"] = _init(cls, fields)
    for name, method in made.items():
        if name == "__hash__" and explicit_hash or name in ("__repr__", "__eq__") and name in body:
            continue
        if name in ("__setattr__", "__delattr__", "__init__") and name in body:
            raise TypeError(f"frozen: {cls.__qualname__} defines {name}: dataclass would refuse it")
        method.__qualname__ = f"{cls.__qualname__}.{name}"
        setattr(cls, name, method)
    if undocumented:  # dataclass's text: the name and the signature
        cls.__doc__ = cls.__name__ + str(inspect.signature(cls)).replace(" -> None", "")
    _THAWED[cls] = cls.__dataclass_params__
    params = copy.copy(cls.__dataclass_params__)
    params.frozen = True
    cls.__dataclass_params__ = params
    return cls
