"""``gaussopt.problem.frozen.frozen`` against ``dataclasses.dataclass(frozen=True)``: the same
fields, signature, freezing, text, equality and hash.

References: the same class bodies decorated by dataclasses itself, and, for every spec of
the shipped problems, a twin class that ``dataclasses.make_dataclass(frozen=True)`` makes
from the spec's fields.
"""

from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass, field

import pytest

from gaussopt.problem import load_problem, shipped_problems
from gaussopt.problem.frozen import frozen


def _pair(decorate):
    @decorate
    class Base:
        a: float
        b: tuple = (1, 2)
        tags: dict = field(default_factory=dict, repr=False, compare=False)
        weight: float = field(default=1.0, hash=False)

    @decorate
    class Child(Base):
        c: str = "x"
        nested: object = None

        def __post_init__(self):
            if self.a < 0:
                raise ValueError("a < 0")

    @decorate
    class Own:
        v: int = 0

        def __repr__(self):
            return f"<own {self.v}>"

        def __eq__(self, other):
            return isinstance(other, Own) and abs(self.v) == abs(other.v)

    @decorate
    class Hashed:
        v: int = 0

        def __hash__(self):
            return 7

    return Base, Child, Own, Hashed


def _same(x, y, reference_x, reference_y):
    assert (x == y) == (reference_x == reference_y)
    assert (x != y) == (reference_x != reference_y)


OURS = _pair(frozen)
THEIRS = _pair(dataclass(frozen=True))


@pytest.mark.parametrize("k", range(4))
def test_frozen_makes_what_dataclass_makes(k):
    ours, theirs = OURS[k], THEIRS[k]
    assert [(f.name, f.default, f.repr, f.compare, f.hash) for f in dataclasses.fields(ours)] == \
           [(f.name, f.default, f.repr, f.compare, f.hash) for f in dataclasses.fields(theirs)]
    assert str(inspect.signature(ours)) == str(inspect.signature(theirs))
    assert ours.__match_args__ == theirs.__match_args__
    assert ours.__dataclass_params__.frozen
    args = {0: (2.5,), 1: (2.5,), 2: (3,), 3: (3,)}[k]
    x, rx = ours(*args), theirs(*args)
    assert repr(x) == repr(rx).replace(theirs.__qualname__, ours.__qualname__)
    assert hash(x) == hash(rx)
    with pytest.raises(dataclasses.FrozenInstanceError):
        x.a = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        del x.b
    assert dataclasses.asdict(x) == dataclasses.asdict(rx)
    assert repr(dataclasses.replace(x)) == repr(x)


def test_equality_hash_and_the_fields_left_out():
    Base, Child, _, _ = OURS
    RBase, RChild, _, _ = THEIRS
    pairs = [((1.0,), (1.0,)), ((1.0,), (2.0,)), ((1.0, (3,)), (1.0, (3,)))]
    for a, b in pairs:
        _same(Base(*a), Base(*b), RBase(*a), RBase(*b))
        _same(Child(*a), Child(*b), RChild(*a), RChild(*b))
    # compare=False and hash=False fields: left out of == and of the hash as dataclass leaves them
    x, y = Base(1.0, tags={"k": 1}, weight=2.0), Base(1.0, tags={}, weight=2.0)
    rx, ry = RBase(1.0, tags={"k": 1}, weight=2.0), RBase(1.0, tags={}, weight=2.0)
    _same(x, y, rx, ry)
    assert hash(x) == hash(y) == hash(rx) == hash(ry)
    assert hash(Base(1.0, weight=3.0)) == hash(RBase(1.0, weight=3.0))
    # another class: not equal (NotImplemented both ways), a parent and its child neither
    assert Base(1.0) != Child(1.0) and (RBase(1.0) != RChild(1.0))
    assert Base(1.0).__eq__(3) is NotImplemented and RBase(1.0).__eq__(3) is NotImplemented
    with pytest.raises(ValueError):
        Child(-1.0)
    with pytest.raises(TypeError):
        Base()


def test_a_class_keeps_its_own_methods():
    _, _, Own, Hashed = OURS
    _, _, ROwn, RHashed = THEIRS
    assert repr(Own(3)) == repr(ROwn(3)) == "<own 3>"
    assert Own(3) == Own(-3) and ROwn(3) == ROwn(-3)
    assert hash(Own(3)) == hash(ROwn(3))  # an __eq__ of its own: dataclass still adds the fields' hash
    assert hash(Hashed(1)) == hash(RHashed(1)) == 7


def test_a_recursive_repr_is_cut_as_dataclass_cuts_it():
    _, Child, _, _ = OURS
    _, RChild, _, _ = THEIRS
    x, rx = Child(1.0, nested=[]), RChild(1.0, nested=[])
    x.nested.append(x)
    rx.nested.append(rx)
    assert repr(x) == repr(rx).replace(RChild.__qualname__, Child.__qualname__)


def _specs(value, seen):
    """Every dataclass instance inside ``value`` (fields, tuples, lists, dict values)."""
    if id(value) in seen:
        return
    seen.add(id(value))
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        yield value
        for f in dataclasses.fields(value):
            yield from _specs(getattr(value, f.name), seen)
    elif isinstance(value, (tuple, list)):
        for v in value:
            yield from _specs(v, seen)
    elif isinstance(value, dict):
        for v in value.values():
            yield from _specs(v, seen)


def test_the_specs_of_the_shipped_problems_read_as_dataclasses_would_show_them():
    checked = set()
    for path in shipped_problems():
        for spec in _specs(load_problem(path), set()):
            cls = type(spec)
            if cls.__repr__.__module__ != "gaussopt.problem.frozen":
                continue  # a class of another kind (a plain dataclass of the robot)
            fields = dataclasses.fields(cls)
            twin = dataclasses.make_dataclass(cls.__name__, [(f.name, f.type, field(repr=f.repr, compare=f.compare,
                                                                                     hash=f.hash)) for f in fields],
                                              frozen=True)
            ref = twin(**{f.name: getattr(spec, f.name) for f in fields})
            assert repr(spec) == repr(ref).replace(twin.__qualname__, cls.__qualname__, 1)
            if all(f.hash is False or not f.compare or _hashable(getattr(spec, f.name)) for f in fields):
                assert hash(spec) == hash(ref)
            assert spec == dataclasses.replace(spec)
            checked.add(cls.__qualname__)
    assert len(checked) >= 8


def _hashable(value) -> bool:
    try:
        hash(value)
    except TypeError:
        return False
    return True


def _type_error(make) -> str:
    with pytest.raises(TypeError) as err:
        make()
    return str(err.value)


@pytest.mark.parametrize("call", [
    lambda C: C(),                      # a required argument missing
    lambda C: C(1.0, (2,), {}, 1.0, 9),  # too many positional arguments
    lambda C: C(1.0, z=3),              # an unknown keyword
    lambda C: C(1.0, a=2.0),            # a value twice
    lambda C: C(b=(1,)),                # missing, with a keyword given
])
def test_bad_arguments_are_refused_with_dataclass_words(call):
    ours, theirs = OURS[0], THEIRS[0]
    assert _type_error(lambda: call(ours)) == _type_error(lambda: call(theirs))


def test_several_missing_arguments_are_named_as_python_names_them():
    @frozen
    class Three:
        a: int
        b: int
        c: int

    @dataclass(frozen=True)
    class RThree:
        a: int
        b: int
        c: int

    assert _type_error(lambda: Three()) == _type_error(lambda: RThree()).replace("RThree", "Three")
    assert _type_error(lambda: Three(1)) == _type_error(lambda: RThree(1)).replace("RThree", "Three")


def test_a_child_is_frozen_and_its_factories_give_fresh_values():
    Base, Child, _, _ = OURS
    x = Child(1.0)
    assert type(x).__dataclass_params__.frozen and Base.__dataclass_params__.frozen
    with pytest.raises(dataclasses.FrozenInstanceError):
        x.c = "y"
    with pytest.raises(dataclasses.FrozenInstanceError):
        object.__getattribute__(x, "__setattr__")("other", 1)  # the class itself: nothing new either
    assert Base(1.0).tags is not Base(1.0).tags
    assert dataclasses.replace(x, c="z").c == "z" and x.c == "x"
    assert [f.name for f in dataclasses.fields(Child)] == ["a", "b", "tags", "weight", "c", "nested"]


def test_a_class_without_a_docstring_gets_dataclass_text():
    @frozen
    class Plain:
        a: float
        b: tuple = (1, 2)

    @dataclass(frozen=True)
    class RPlain:
        a: float
        b: tuple = (1, 2)

    assert Plain.__doc__ == RPlain.__doc__.replace("RPlain", "Plain")
