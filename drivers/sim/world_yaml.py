"""Typed reading of a world file's YAML (used by :mod:`drivers.sim.spec`): :class:`KeyReader`
walks one mapping and remembers which keys it used, so an unknown key is an error;
:func:`converters` checks each value's type and range. Every error is a :class:`WorldError`
naming the file and the key path (``objects[2].size[1]: must be > 0, got -1.0``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

__all__ = ["Convert", "KeyReader", "WorldError", "converters"]

T = TypeVar("T")
#: a checking conversion: (raw YAML value, key path) -> value, or :class:`WorldError`
Convert = Callable[[Any, str], Any]


class WorldError(ValueError):
    """A world file is invalid; names the file and the key path."""

    def __init__(self, source: str, key_path: str, message: str):
        self.source = source
        self.key_path = key_path
        self.message = message
        super().__init__(f"{source}: {key_path}: {message}" if key_path else f"{source}: {message}")


class KeyReader:
    """Typed access to one YAML mapping with errors that name the key path."""

    def __init__(self, data: Any, source: str, path: str):
        if not isinstance(data, dict):
            raise WorldError(source, path, f"expected a mapping, got {type(data).__name__}")
        self.data: dict[str, Any] = data
        self.source = source
        self.path = path
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def error(self, name: str, message: str) -> WorldError:
        return WorldError(self.source, self.key(name), message)

    def get(self, name: str, default: T, convert: Callable[[Any, str], T]) -> T:
        self.used.add(name)
        if name not in self.data:
            return default
        return convert(self.data[name], self.key(name))

    def require(self, name: str, convert: Callable[[Any, str], T]) -> T:
        if name not in self.data:
            raise self.error(name, "required key is missing")
        return self.get(name, cast(T, None), convert)

    def child(self, name: str, index: int | None = None) -> KeyReader:
        value = self.data[name] if index is None else self.data[name][index]
        key = self.key(name) if index is None else f"{self.key(name)}[{index}]"
        return KeyReader(value, self.source, key)

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise self.error(unknown[0], f"unknown key (known here: {', '.join(sorted(self.used))})")


def converters(source: str) -> dict[str, Convert]:
    """The checking conversions by name (``number``, ``positive``, ``vec2``, ``rgb``, ...) for
    values of the file ``source``."""
    def number(value: Any, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise WorldError(source, key, f"expected a number, got {value!r}")
        return float(value)

    def positive(value: Any, key: str) -> float:
        out = number(value, key)
        if out <= 0:
            raise WorldError(source, key, f"must be > 0, got {out}")
        return out

    def integer(value: Any, key: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise WorldError(source, key, f"expected a positive integer, got {value!r}")
        return value

    def text(value: Any, key: str) -> str:
        if not isinstance(value, str):
            raise WorldError(source, key, f"expected a string, got {value!r}")
        return value

    def boolean(value: Any, key: str) -> bool:
        if not isinstance(value, bool):
            raise WorldError(source, key, f"expected true or false, got {value!r}")
        return value

    def vector(n: int, item: Callable[[Any, str], float]) -> Callable[[Any, str], tuple[float, ...]]:
        def convert(value: Any, key: str) -> tuple[float, ...]:
            if not isinstance(value, list | tuple) or len(value) != n:
                raise WorldError(source, key, f"expected a list of {n} numbers, got {value!r}")
            return tuple(item(v, f"{key}[{i}]") for i, v in enumerate(value))
        return convert

    def rgb(value: Any, key: str) -> tuple[float, ...]:
        out = vector(3, number)(value, key)
        if not all(0.0 <= c <= 1.0 for c in out):
            raise WorldError(source, key, f"colour components must be in [0, 1], got {value!r}")
        return out

    return {"number": number, "positive": positive, "integer": integer, "text": text,
            "boolean": boolean, "vec2": vector(2, number), "vec3": vector(3, number),
            "size2": vector(2, positive), "size3": vector(3, positive), "rgb": rgb}
