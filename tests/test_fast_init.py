"""missions.fast_init: the faster __init__ of the frozen dataclasses of the control step is
the dataclass's own (same parameters, same instance), and refuses the classes it cannot
stand in for."""

from __future__ import annotations

import dataclasses
import inspect
from dataclasses import InitVar, dataclass, field

import numpy as np
import pytest

from companion.attitude_setpoint import AttitudeSetpoint
from companion.controller import ControlOutput, VehicleState
from companion.trajectory import RefSample
from missions.fast_init import fast_frozen_init
from sitl.autopilot import AttitudeTarget
from sitl.sensors import EstimatedState

DECORATED = (VehicleState, ControlOutput, EstimatedState, AttitudeSetpoint, RefSample,
             AttitudeTarget)


def _reference(cls: type, *args: object, **kwargs: object) -> object:
    """An instance made by the dataclass's generated __init__."""
    obj = cls.__new__(cls)
    cls._generated_init(obj, *args, **kwargs)
    return obj


def _same(a: object, b: object) -> bool:
    """The same fields holding the very same objects (a default factory's aside)."""
    return list(vars(a)) == list(vars(b)) and all(
        x is y for x, y in zip(vars(a).values(), vars(b).values(), strict=True))


@pytest.mark.parametrize("cls", DECORATED, ids=lambda c: c.__name__)
def test_the_parameters_and_the_instance_are_the_dataclasses(cls: type) -> None:
    fast, generated = inspect.signature(cls.__init__), inspect.signature(cls._generated_init)
    assert list(fast.parameters) == list(generated.parameters)
    for name, p in fast.parameters.items():
        q = generated.parameters[name]
        assert (p.kind, p.annotation) == (q.kind, q.annotation), name
        factory = cls.__dataclass_fields__.get(name)
        if factory is None or factory.default_factory is dataclasses.MISSING:
            assert p.default is q.default, name
    # every field given, by position and by keyword; then the defaults left out
    fields = dataclasses.fields(cls)
    values = [object() for _ in fields]
    assert _same(cls(*values), _reference(cls, *values))
    by_name = {f.name: v for f, v in zip(fields, values, strict=True)}
    assert _same(cls(**by_name), _reference(cls, **by_name))
    required = [v for f, v in zip(fields, values, strict=True)
                if f.default is dataclasses.MISSING and
                f.default_factory is dataclasses.MISSING]
    fast_obj, ref_obj = cls(*required), _reference(cls, *required)
    for f in fields:
        a, b = getattr(fast_obj, f.name), getattr(ref_obj, f.name)
        if f.default_factory is not dataclasses.MISSING:  # a fresh one each, equal
            assert a is not b and type(a) is type(b) and np.array_equal(a, b)
        else:
            assert a is b
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(fast_obj, fields[0].name, 1.0)
    with pytest.raises(TypeError):
        cls(*values, object())  # one too many, as before


def test_eq_hash_repr_replace_are_unchanged() -> None:
    p = np.array([1.0, 2.0, 3.0])
    a, b = VehicleState(1.0, p, p, True), _reference(VehicleState, 1.0, p, p, True)
    assert repr(a) == repr(b) and a.on_ground is True
    t1, t2 = AttitudeTarget(None, 0.5), _reference(AttitudeTarget, None, 0.5)
    assert t1 == t2 and hash(t1) == hash(t2)
    moved = dataclasses.replace(a, time_s=2.0)
    assert moved.time_s == 2.0 and moved.pos_enu_m is p


def _refused() -> list[type]:
    @dataclass
    class NotFrozen:
        x: float

    @dataclass(frozen=True, slots=True)
    class Slotted:
        x: float

    @dataclass(frozen=True)
    class PostInit:
        x: float

        def __post_init__(self) -> None:
            pass

    @dataclass(frozen=True)
    class WithInitVar:
        x: float
        y: InitVar[float] = 0.0

    @dataclass(frozen=True)
    class KeywordOnly:
        x: float = field(kw_only=True)

    @dataclass(frozen=True)
    class NotInInit:
        x: float = field(default=0.0, init=False)

    return [NotFrozen, Slotted, PostInit, WithInitVar, KeywordOnly, NotInInit]


@pytest.mark.parametrize("index", range(6))
def test_what_it_cannot_stand_in_for_is_refused(index: int) -> None:
    cls = _refused()[index]
    with pytest.raises(TypeError):
        fast_frozen_init(cls)
