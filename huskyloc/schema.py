"""A small typed loader: YAML mappings -> frozen dataclasses, with errors that name the file
and the key path (``beacon.url: expected a string, got 3``).

Supported field types: ``bool``, ``int``, ``float`` (ints accepted), ``str``, ``X | None``,
``Literal[...]``, ``tuple[T, ...]``, fixed ``tuple[T1, T2]``, ``list[T]`` and nested frozen
dataclasses. Numeric ranges come from field metadata built with :func:`num`; a tuple of numbers
is checked element by element (a bound may be one number for all, or one per element).

Rejected everywhere, whatever the field: NaN and infinities (a timeout of ``.inf`` protects
nothing), empty or blank strings (an empty path or URL is always a mistake), strings with a NUL
character (no path can hold one) and mapping keys that are not strings.
"""

from __future__ import annotations

import dataclasses
import math
import operator
import types
import typing
from collections.abc import Callable
from dataclasses import MISSING, field
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

from huskyloc.errors import ConfigError

__all__ = ["Bound", "build", "num"]

T = TypeVar("T")


Bound = float | tuple[float, ...] | None


def num(default: Any, *, ge: Bound = None, gt: Bound = None, le: Bound = None, lt: Bound = None,
        doc: str = "") -> Any:
    """A dataclass field with a numeric range checked by :func:`build`. For a tuple field a
    bound given as a tuple applies element by element; a single number applies to every element."""
    return field(default=default, metadata={"ge": ge, "gt": gt, "le": le, "lt": lt, "doc": doc})


def _type_name(tp: Any) -> str:
    names = {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}
    if tp in names:
        return names[tp]
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    return str(tp).replace("typing.", "")


def _describe(value: Any) -> str:
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    return repr(value)


def _convert(tp: Any, value: Any, source: str, path: str) -> Any:
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        options = get_args(tp)
        if value is None and type(None) in options:
            return None
        errors: list[ConfigError] = []
        for option in options:
            if option is type(None):
                continue
            try:
                return _convert(option, value, source, path)
            except ConfigError as exc:
                errors.append(exc)
        if len(errors) == 1:
            raise errors[0]
        wanted = " or ".join(_type_name(o) for o in options)
        raise ConfigError(source, path, f"expected {wanted}, got {_describe(value)}")
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            raise ConfigError(source, path,
                              f"expected one of {', '.join(map(repr, choices))}, got {_describe(value)}")
        return value
    if origin is tuple or origin is list:
        args = get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(source, path, f"expected a list, got {_describe(value)}")
        if origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            if len(value) != len(args):
                raise ConfigError(source, path, f"expected a list of {len(args)} items, got {len(value)}")
            pairs = enumerate(zip(args, value, strict=True))
            return tuple(_convert(a, v, source, f"{path}[{i}]") for i, (a, v) in pairs)
        item = args[0]
        items = [_convert(item, v, source, f"{path}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(source, path, f"expected a mapping, got {_describe(value)}")
        return build(typing.cast(type[Any], tp), value, source, path)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, path, f"expected a boolean, got {_describe(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, path, f"expected an integer, got {_describe(value)}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(source, path, f"expected a number, got {_describe(value)}")
        try:
            number = float(value)
        except OverflowError:  # an int beyond any float: no physical quantity is that large
            raise ConfigError(source, path, f"expected a finite number, got {_describe(value)}") from None
        if not math.isfinite(number):
            raise ConfigError(source, path, f"expected a finite number, got {_describe(value)}")
        return number
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, path, f"expected a string, got {_describe(value)}")
        if not value.strip():
            raise ConfigError(source, path, f"expected a non-empty string, got {_describe(value)}")
        if "\0" in value:
            raise ConfigError(source, path, "a NUL character is not allowed here")
        return value
    raise TypeError(f"unsupported config type {tp!r} at {path}")  # a schema bug, not input


_CHECKS: tuple[tuple[str, Callable[[float, float], bool], str], ...] = (
    ("ge", operator.ge, ">="), ("gt", operator.gt, ">"),
    ("le", operator.le, "<="), ("lt", operator.lt, "<"))


def _check_range(meta: typing.Mapping[str, Any], value: Any, source: str, path: str) -> None:
    if isinstance(value, tuple | list):  # a tuple of numbers: every element
        for i, item in enumerate(value):
            _check_scalar(meta, item, i, source, f"{path}[{i}]")
        return
    _check_scalar(meta, value, None, source, path)


def _check_scalar(meta: typing.Mapping[str, Any], value: Any, index: int | None, source: str,
                  path: str) -> None:
    if not isinstance(value, int | float) or isinstance(value, bool):
        return
    for key, ok, sym in _CHECKS:
        bound = meta.get(key)
        if isinstance(bound, tuple):
            bound = bound[index] if index is not None and index < len(bound) else None
        if bound is not None and not ok(value, bound):
            raise ConfigError(source, path, f"must be {sym} {bound}, got {value}")


def build(cls: type[T], data: typing.Mapping[str, Any] | None, source: str, path: str = "") -> T:
    """Build dataclass ``cls`` from ``data``; unknown keys and bad values raise ConfigError."""
    data = dict(data or {})
    prefix = f"{path}." if path else ""
    for key in data:
        if not isinstance(key, str):  # YAML allows `1: x` or `[a]: b`; no config key is one
            raise ConfigError(source, f"{prefix}{key!r}", "keys must be strings")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        known = ", ".join(sorted(fields))
        raise ConfigError(source, f"{prefix}{unknown[0]}", f"unknown key (known keys here: {known})")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        key_path = f"{path}.{name}" if path else name
        if name in data:
            value = _convert(hints[name], data[name], source, key_path)
        elif f.default is not MISSING:
            value = f.default
        elif f.default_factory is not MISSING:
            value = f.default_factory()
        elif dataclasses.is_dataclass(hints[name]):
            value = build(hints[name], {}, source, key_path)
        else:
            raise ConfigError(source, key_path, "required key is missing")
        _check_range(f.metadata, value, source, key_path)
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except ValueError as exc:  # cross-field checks in __post_init__; "field: why" names the key
        head, sep, rest = str(exc).partition(": ")
        if sep and head in fields:
            raise ConfigError(source, f"{prefix}{head}", rest) from None
        raise ConfigError(source, path, str(exc)) from None
