"""Pickling of the frozen slotted dataclasses a robot's checkpoint holds, without
`dataclasses.fields` per object.

A frozen dataclass with `slots=True` pickles through the `__getstate__` that
`dataclasses` gives it: the list of its fields' values, the fields looked up again by
`dataclasses.fields` for every object (a fifth of a checkpoint's time). `fast_state`
gives a class the same two methods over its field names computed once: the same state,
hence the same bytes, and the same objects back.
"""

from __future__ import annotations

import dataclasses
import operator
from typing import Any, TypeVar

T = TypeVar("T")


def fast_state(cls: type[T]) -> type[T]:
    """`cls` (a frozen dataclass with `slots=True`, decorated after `@dataclass`) with a
    `__getstate__` and `__setstate__` equal to those of `dataclasses` but over a tuple of
    its field names made once. Raises TypeError for any other class."""
    params = getattr(cls, "__dataclass_params__", None)
    if params is None or not params.frozen or "__slots__" not in cls.__dict__:
        raise TypeError(f"{cls.__qualname__} is not a frozen dataclass with slots=True")
    names = tuple(f.name for f in dataclasses.fields(cls))  # type: ignore[arg-type]
    if not names:
        raise TypeError(f"{cls.__qualname__} has no fields to pickle")
    if len(names) == 1:
        only = names[0]

        def __getstate__(self: Any) -> list[Any]:
            return [getattr(self, only)]
    else:
        get = operator.attrgetter(*names)

        def __getstate__(self: Any) -> list[Any]:
            return list(get(self))

    def __setstate__(self: Any, state: list[Any]) -> None:
        for name, value in zip(names, state, strict=False):
            object.__setattr__(self, name, value)  # frozen: as dataclasses' own does

    __getstate__.__qualname__ = f"{cls.__qualname__}.__getstate__"
    __setstate__.__qualname__ = f"{cls.__qualname__}.__setstate__"
    cls.__getstate__ = __getstate__  # type: ignore[method-assign]
    cls.__setstate__ = __setstate__  # type: ignore[attr-defined]
    return cls
