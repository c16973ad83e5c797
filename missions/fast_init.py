"""A faster ``__init__`` for the frozen dataclasses made on every control step.

A frozen dataclass's generated ``__init__`` stores each field with
``object.__setattr__(self, name, value)`` (its own ``__setattr__`` refuses): on CPython
3.11 about 75 ns a field, 0.64 us for five, against 0.27 us storing them in the instance's
``__dict__``. The lockstep runner makes about 12,600 of them in a Scenario 1 flight (the
estimate, the companion's state, its reference, setpoint and output, the attitude target),
about 2.5 % of the flight's CPU.

``fast_frozen_init`` replaces the generated ``__init__`` of such a class by one with the
same parameters (names, order, defaults, default factories) that writes the instance's
``__dict__`` directly; everything else stays the dataclass's (the instance is still frozen:
assignment raises ``FrozenInstanceError``; ``eq``, ``hash``, ``repr``, ``replace``, pickling
are unchanged). Only for plain classes: it refuses (TypeError) slots, ``__post_init__``,
``InitVar`` or keyword-only fields, fields left out of ``__init__``, and a field a class
attribute with ``__set__`` would have intercepted (a descriptor ``object.__setattr__``
would have called). The generated ``__init__`` is kept as ``_generated_init`` (the tests hold
the two equal).
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

T = TypeVar("T")


class _Factory:
    """The default of a parameter whose field has a default factory (shown as <factory>,
    as dataclasses shows it)."""

    def __repr__(self) -> str:
        return "<factory>"


_FACTORY = _Factory()


def fast_frozen_init(cls: type[T]) -> type[T]:
    """Give the frozen dataclass ``cls`` the faster ``__init__`` (module docstring)."""
    params = getattr(cls, "__dataclass_params__", None)
    if params is None or not params.frozen:
        raise TypeError(f"{cls.__qualname__}: not a frozen dataclass")
    if "__slots__" in cls.__dict__:
        raise TypeError(f"{cls.__qualname__}: has slots (no instance __dict__)")
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"{cls.__qualname__}: has __post_init__")
    if len(dataclasses.fields(cls)) != len(cls.__dataclass_fields__):
        raise TypeError(f"{cls.__qualname__}: has InitVar or ClassVar pseudo-fields")
    env: dict[str, Any] = {"_FACTORY": _FACTORY}
    args, body = ["self"], ["    d = self.__dict__"]
    for f in dataclasses.fields(cls):
        if not f.init or f.kw_only:
            raise TypeError(f"{cls.__qualname__}.{f.name}: init=False or keyword-only")
        if f.name in ("self", "d") or f.name.startswith("_fast_"):
            raise TypeError(f"{cls.__qualname__}.{f.name}: a name the __init__ uses")
        if hasattr(type(getattr(cls, f.name, None)), "__set__"):
            raise TypeError(f"{cls.__qualname__}.{f.name}: a descriptor")
        if f.default is not dataclasses.MISSING:
            env[f"_fast_default_{f.name}"] = f.default
            args.append(f"{f.name}=_fast_default_{f.name}")
            body.append(f"    d[{f.name!r}] = {f.name}")
        elif f.default_factory is not dataclasses.MISSING:
            env[f"_fast_factory_{f.name}"] = f.default_factory
            args.append(f"{f.name}=_FACTORY")
            body.append(f"    d[{f.name!r}] = _fast_factory_{f.name}() if {f.name} is _FACTORY "
                        f"else {f.name}")
        else:
            args.append(f.name)
            body.append(f"    d[{f.name!r}] = {f.name}")
    source = f"def __init__({', '.join(args)}) -> None:\n" + "\n".join(body) + "\n"
    exec(source, env)  # (our own source, from the field names)
    init = env["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__module__ = cls.__module__
    init.__doc__ = cls.__init__.__doc__
    init.__annotations__ = dict(cls.__init__.__annotations__)
    cls._generated_init = cls.__init__  # type: ignore[attr-defined]
    cls.__init__ = init  # type: ignore[misc]
    return cls
