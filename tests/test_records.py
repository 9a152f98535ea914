"""mobman_pin._records.record against dataclasses.dataclass: the same class, the same behaviour.

Every case defines one class body twice, once with ``@dataclass(...)`` and once with
``@record(...)``, and compares what users of the class see: constructor, defaults, repr, ==,
hash, frozen assignment, dataclasses.fields/replace/asdict, inheritance, methods of the body.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from mobman_pin._records import record

ROOT = Path(__file__).resolve().parents[1]


def _pair(frozen: bool, eq: bool = True):
    def body(deco):
        @deco
        class Spec:
            """A spec."""

            name: str
            gains: tuple = ()
            scale: float = 1.0
            note: str = field(default="", repr=False)
            cache: dict = field(default_factory=dict, compare=False, repr=False)
            key: int = field(default=0, hash=False)

            def doubled(self) -> float:
                return 2 * self.scale

        return Spec

    kw = dict(frozen=frozen) if eq else dict(frozen=frozen, eq=False)
    return body(dataclass(**kw)), body(record(**kw))


@pytest.mark.parametrize("frozen", [True, False])
def test_record_behaves_as_dataclass(frozen):
    D, R = _pair(frozen)
    args = dict(name="a", gains=(1, 2), scale=3.0, note="n", key=4)
    d, r = D(**args), R(**args)
    assert repr(r) == repr(d).replace(D.__qualname__, R.__qualname__)
    assert "note" not in repr(r) and "cache" not in repr(r)
    assert r == R(**args) and r != R(**{**args, "scale": 4.0})
    assert r == R(**{**args, "cache": {"x": 1}})  # compare=False
    assert (r == d) is False  # another class: NotImplemented both ways, then identity
    assert r.__eq__(d) is NotImplemented and d.__eq__(r) is NotImplemented
    assert [f.name for f in dataclasses.fields(r)] == [f.name for f in dataclasses.fields(d)]
    assert dataclasses.asdict(r) == dataclasses.asdict(d)
    assert dataclasses.replace(r, scale=5.0).scale == 5.0 and r.doubled() == 6.0
    assert R(name="b").gains == () and R(name="b").cache == {} and R(name="b").cache is not r.cache
    assert R.__match_args__ == D.__match_args__
    assert R.__doc__ == "A spec."
    if frozen:
        assert hash(r) == hash(d)  # the same field tuple: hash=False and compare=False left out
        assert hash(r) == hash(R(**{**args, "key": 99, "cache": {"y": 2}}))
        with pytest.raises(dataclasses.FrozenInstanceError):
            r.scale = 2.0  # type: ignore[misc]
        with pytest.raises(dataclasses.FrozenInstanceError):
            del r.name  # type: ignore[misc]
    else:
        assert D.__hash__ is None and R.__hash__ is None
        with pytest.raises(TypeError):
            hash(r)
        r.scale = 2.0
        assert r.doubled() == 4.0


def test_record_eq_false_keeps_identity_and_the_body_s_methods():
    D, R = _pair(frozen=True, eq=False)
    a, b = R(name="a"), R(name="a")
    assert a != b and a == a and hash(a) != hash(b)
    assert repr(a) == repr(D(name="a")).replace(D.__qualname__, R.__qualname__)

    @record(frozen=True)
    class Own:
        x: float

        def __eq__(self, other):
            return isinstance(other, Own) and abs(self.x - other.x) < 1.0

        def __repr__(self):
            return "own"

    assert Own(1.0) == Own(1.5) and repr(Own(1.0)) == "own"
    # dataclass(eq=True, frozen=True) adds a field hash to a body that defines only __eq__
    assert hash(Own(1.0)) == hash((1.0,))


def test_record_recursion_inheritance_and_post_init():
    @record
    class Node:
        value: int
        children: list = field(default_factory=list)

        def __post_init__(self):
            if self.value < 0:
                raise ValueError("value must be >= 0")

    n = Node(1)
    n.children.append(n)
    assert repr(n) == "test_record_recursion_inheritance_and_post_init.<locals>.Node(value=1, " \
                      "children=[...])"
    with pytest.raises(ValueError, match=">= 0"):
        Node(-1)

    @record(frozen=True)
    class Base:
        a: int

    @record(frozen=True)
    class Child(Base):
        b: int = 2

    c = Child(1)
    assert (c.a, c.b) == (1, 2) and c == Child(1, 2) and c != Base(1)
    assert hash(c) == hash((1, 2))
    assert "Child(a=1, b=2)" in repr(c)
    with pytest.raises(TypeError):  # dataclass's own rule: no mutable child of a frozen base
        @record
        class Bad(Base):
            b: int = 0


def test_the_package_s_records():
    """The scenario specs (records) compare, hash and print as dataclasses do: a scenario read
    twice is equal, a changed one is not, and a frozen spec is hashable."""
    from mobman_pin.scenarios import load_scenario

    a = load_scenario(ROOT / "scenarios" / "paper.toml")
    b = load_scenario(ROOT / "scenarios" / "paper.toml")
    assert a == b
    assert dataclasses.replace(a.simulation, duration=1.0) != a.simulation
    assert hash(a.simulation) == hash(b.simulation)
    with pytest.raises(TypeError):  # a mapping field: unhashable, as a dataclass is
        hash(a.robot)
    assert repr(a.simulation).startswith("SimulationSpec(") and "duration=" in repr(a.simulation)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.simulation.duration = 1.0  # type: ignore[misc]
    m = a.plant_true.motors.parameters(4)
    assert dataclasses.is_dataclass(m) and repr(m).startswith("MotorParameters(")


def test_frozen_guards_are_dataclass_s():
    """A frozen record's __setattr__/__delattr__ (closures on Python 3.11) refuse what
    dataclass's refuse, with the same words, and let a plain subclass set its own attributes."""
    D, R = _pair(frozen=True)
    for cls in (D, R):
        x = cls(name="a")
        with pytest.raises(dataclasses.FrozenInstanceError) as e:
            x.scale = 2.0
        assert str(e.value) == "cannot assign to field 'scale'"
        with pytest.raises(dataclasses.FrozenInstanceError) as e:
            x.other = 1  # not a field, but on the record's own class
        assert str(e.value) == "cannot assign to field 'other'"
        with pytest.raises(dataclasses.FrozenInstanceError) as e:
            del x.name
        assert str(e.value) == "cannot delete field 'name'"

        class Plain(cls):  # not a dataclass: its own attributes, not the fields
            pass

        p = Plain(name="b")
        p.extra = 1
        assert p.extra == 1
        with pytest.raises(dataclasses.FrozenInstanceError):
            p.name = "c"
    assert R.__setattr__.__qualname__.endswith("Spec.__setattr__")
    # what record lends dataclass while it works is given back
    import mobman_pin._records as records

    assert getattr(dataclasses, "_frozen_get_del_attr", None) is not records._frozen_guards
