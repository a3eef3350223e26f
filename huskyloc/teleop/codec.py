"""Pure decoders for teleop input (no I/O): Linux joystick (``/dev/input/js*``), evdev
(``/dev/input/event*``) and terminal key bytes. Push parsers: ``feed(chunk) -> events``,
partial records are kept for the next chunk.

- joystick ``struct js_event`` (linux/joystick.h): ``u32 time_ms, s16 value, u8 type, u8 number``,
  little-endian on every Linux target we run on; ``type`` bit 0x80 marks the synthetic events
  the kernel sends on open to report the initial state.
- evdev ``struct input_event`` (linux/input.h): ``struct timeval`` (two C longs) then
  ``u16 type, u16 code, s32 value``, native layout: 24 bytes on 64-bit, 16 on 32-bit.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import StrEnum

__all__ = [
    "EV_ABS",
    "EV_KEY",
    "EV_SYN",
    "JS_EVENT_AXIS",
    "JS_EVENT_BUTTON",
    "JS_EVENT_INIT",
    "SYN_DROPPED",
    "EvdevCodec",
    "InputEvent",
    "JoystickCodec",
    "JsEvent",
    "Key",
    "KeyboardCodec",
]

JS_EVENT_BUTTON = 0x01
JS_EVENT_AXIS = 0x02
JS_EVENT_INIT = 0x80

EV_SYN = 0x00
EV_KEY = 0x01
EV_ABS = 0x03
SYN_REPORT = 0
SYN_DROPPED = 3


@dataclass(frozen=True, slots=True)
class JsEvent:
    time_ms: int
    value: int
    type: int
    number: int

    @property
    def is_init(self) -> bool:
        return bool(self.type & JS_EVENT_INIT)

    @property
    def kind(self) -> int:
        """JS_EVENT_BUTTON or JS_EVENT_AXIS (the init flag removed)."""
        return self.type & ~JS_EVENT_INIT

    def pack(self) -> bytes:
        return JoystickCodec.STRUCT.pack(self.time_ms & 0xFFFFFFFF, self.value, self.type, self.number)


class _RecordCodec:
    """Fixed-size record splitter shared by the two device codecs."""

    STRUCT: struct.Struct

    def __init__(self) -> None:
        self._pending = b""
        self.records = 0

    def _split(self, chunk: bytes) -> list[tuple[int, ...]]:
        data = self._pending + chunk
        size = self.STRUCT.size
        whole = len(data) - len(data) % size
        self._pending = data[whole:]
        self.records += whole // size
        return [self.STRUCT.unpack_from(data, offset) for offset in range(0, whole, size)]

    def reset(self) -> None:
        """Forget a partial record (after the device was reopened)."""
        self._pending = b""


class JoystickCodec(_RecordCodec):
    STRUCT = struct.Struct("<IhBB")

    def feed(self, chunk: bytes) -> list[JsEvent]:
        return [JsEvent(*fields) for fields in self._split(chunk)]


@dataclass(frozen=True, slots=True)
class InputEvent:
    sec: int
    usec: int
    type: int
    code: int
    value: int

    def pack(self) -> bytes:
        return EvdevCodec.STRUCT.pack(self.sec, self.usec, self.type, self.code, self.value)


class EvdevCodec(_RecordCodec):
    STRUCT = struct.Struct("@llHHi")

    def feed(self, chunk: bytes) -> list[InputEvent]:
        return [InputEvent(*fields) for fields in self._split(chunk)]


class Key(StrEnum):
    FORWARD = "forward"
    BACK = "back"
    LEFT = "left"
    RIGHT = "right"
    FORWARD_LEFT = "forward_left"
    FORWARD_RIGHT = "forward_right"
    STOP = "stop"
    RELEASE = "release"


#: (key, turbo) per byte; upper case (shift held) is turbo
_KEY_BYTES: dict[bytes, Key] = {b"w": Key.FORWARD, b"s": Key.BACK, b"a": Key.LEFT, b"d": Key.RIGHT,
                                b"q": Key.FORWARD_LEFT, b"e": Key.FORWARD_RIGHT, b" ": Key.STOP,
                                b"x": Key.STOP, b"r": Key.RELEASE}
_ARROWS: dict[bytes, Key] = {b"A": Key.FORWARD, b"B": Key.BACK, b"C": Key.RIGHT, b"D": Key.LEFT}


class KeyboardCodec:
    """Terminal bytes -> (Key, turbo). Arrow keys arrive as ``ESC [ A..D`` (or ``ESC O A..D``);
    unknown bytes are ignored, an incomplete escape sequence waits for the next chunk."""

    def __init__(self) -> None:
        self._pending = b""

    def feed(self, chunk: bytes) -> list[tuple[Key, bool]]:
        data = self._pending + chunk
        self._pending = b""
        keys: list[tuple[Key, bool]] = []
        i = 0
        while i < len(data):
            byte = data[i:i + 1]
            if byte == b"\x1b":
                if len(data) - i < 3:
                    self._pending = data[i:]
                    break
                if data[i + 1:i + 2] in (b"[", b"O") and data[i + 2:i + 3] in _ARROWS:
                    keys.append((_ARROWS[data[i + 2:i + 3]], False))
                    i += 3
                    continue
                i += 1
                continue
            lower = byte.lower()
            if lower in _KEY_BYTES:
                keys.append((_KEY_BYTES[lower], byte != lower))
            i += 1
        return keys
