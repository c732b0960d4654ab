"""A config dataclass's fields checked against their type hints, with a one-line
`ConfigError` naming the first field of the wrong type (`check_types`); used by
`mjpid.learning.config`'s `AgentConfig` and `TrainConfig`."""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing

from mjpid.errors import ConfigError


def _describe(hint) -> str:
    """What a value of type `hint` is called in an error message."""
    if hint is type(None):
        return "null"
    names = {bool: "true or false", int: "an integer", float: "a finite number", str: "a string"}
    if hint in names:
        return names[hint]
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in args)
    if typing.get_origin(hint) is tuple:
        plural = {int: "integers", float: "finite numbers", str: "strings", bool: "booleans"}
        items = plural.get(args[0], str(args[0]))
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a non-empty list of {items}"
        return f"a list of {len(args)} {items}"
    return getattr(hint, "__name__", str(hint))


def _matches(value, hint) -> bool:
    """Whether `value` is of the (dataclass field) type `hint`; numbers must be finite."""
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return (
            isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
        )
    if hint is str:
        return isinstance(value, str)
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return any(_matches(value, a) for a in args)
    if typing.get_origin(hint) is tuple:
        if not isinstance(value, tuple):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            return len(value) > 0 and all(_matches(v, args[0]) for v in value)
        return len(value) == len(args) and all(
            _matches(v, a) for v, a in zip(value, args, strict=True)
        )
    return isinstance(value, hint)


def check_types(obj, prefix: str = "") -> None:
    """ConfigError (one line) for the first field of dataclass `obj` whose value has the wrong type."""
    hints = typing.get_type_hints(type(obj))
    for field in dataclasses.fields(obj):
        value = getattr(obj, field.name)
        if not _matches(value, hints[field.name]):
            shown = list(value) if isinstance(value, tuple) else value
            raise ConfigError(
                f"{prefix}{field.name} must be {_describe(hints[field.name])}, "
                f"got {json.dumps(shown) if _jsonable(shown) else repr(shown)}"
            )


def _jsonable(value) -> bool:
    try:
        json.dumps(value, allow_nan=False)
    except (TypeError, ValueError):
        return False
    return True
