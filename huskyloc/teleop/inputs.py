"""Teleop input devices: a reader thread per device feeding a codec and a mapper.

- :class:`GamepadInput`: a joystick (``/dev/input/js*``) or evdev (``/dev/input/event*``)
  device node, or any file that speaks the same structs (a FIFO in the tests). EOF or a read
  error is *loss*: the state drops to released at once (base stops) and the node is reopened
  every ``reopen_interval_s``; after a reopen motion needs a fresh dead-man press.
- :class:`KeyboardInput`: keys from a terminal (stdin over SSH) in cbreak mode (termios;
  ``ISIG`` stays on, so Ctrl-C still stops capture gracefully); settings restored on close.
"""

from __future__ import annotations

import errno
import fcntl
import os
import select
import struct
import threading
from abc import ABC, abstractmethod
from types import TracebackType
from typing import Any, Generic, Protocol, Self, TypeVar

import structlog

from drivers.clock import Clock
from huskyloc.config import TeleopConfig
from huskyloc.errors import InputError
from huskyloc.teleop.codec import EvdevCodec, JoystickCodec, KeyboardCodec
from huskyloc.teleop.control import GamepadMapper, KeyboardMapper, TeleopState

__all__ = ["GamepadInput", "KeyboardInput", "TeleopInput", "open_teleop_input"]

log = structlog.get_logger(__name__)

POLL_S = 0.05
READ_BYTES = 4096
_ABSINFO = struct.Struct("6i")  # value, minimum, maximum, fuzz, flat, resolution

def _eviocgabs(axis: int) -> int:
    """``EVIOCGABS(axis)`` = ``_IOR('E', 0x40 + axis, struct input_absinfo)``."""
    read_dir = 2
    return (read_dir << 30) | (_ABSINFO.size << 16) | (ord("E") << 8) | (0x40 + axis)

class TeleopInput(ABC):
    """A started input device; :meth:`state` is safe to call from any thread."""

    def __init__(self, clock: Clock, name: str):
        self.clock = clock
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run_safely, name=name, daemon=True)
        self.losses = 0

    @abstractmethod
    def state(self) -> TeleopState: ...

    @abstractmethod
    def _run(self) -> None: ...

    def _run_safely(self) -> None:
        try:
            self._run()
        except Exception:  # a dead reader must read as a lost device, never as held
            log.exception("teleop.reader_failed")
            self._on_reader_death()

    @abstractmethod
    def _on_reader_death(self) -> None: ...

    def start(self) -> Self:
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class _Mapper(Protocol):
    state: TeleopState

    def disconnect(self) -> None: ...


_MapperT = TypeVar("_MapperT", bound=_Mapper)


class _MappedInput(TeleopInput, Generic[_MapperT]):
    """An input whose state is its mapper's, read under the lock."""

    _mapper: _MapperT

    def state(self) -> TeleopState:
        with self._lock:
            return self._mapper.state

    def _on_reader_death(self) -> None:
        with self._lock:
            self._mapper.disconnect()


class GamepadInput(_MappedInput[GamepadMapper]):
    """A joystick or evdev node; see the module docstring for the loss rule."""

    def __init__(self, config: TeleopConfig, clock: Clock, *, evdev: bool = False):
        super().__init__(clock, "teleop-evdev" if evdev else "teleop-joystick")
        self.config = config
        self.path = config.device
        self.evdev = evdev
        self._codec: JoystickCodec | EvdevCodec = EvdevCodec() if evdev else JoystickCodec()
        self._mapper = GamepadMapper(config, evdev=evdev)

    def _open(self) -> int | None:
        try:
            fd = os.open(self.path, os.O_RDONLY | os.O_NONBLOCK)
        except OSError as exc:
            log.debug("teleop.open_failed", device=self.path, error=exc.strerror)
            return None
        ranges = self._axis_ranges(fd) if self.evdev else {}
        self._codec.reset()
        with self._lock:
            self._mapper.axis_ranges.update(ranges)
            self._mapper.connect(self.clock.monotonic())
        log.info("teleop.device_opened", device=self.path, evdev=self.evdev)
        return fd

    def _axis_ranges(self, fd: int) -> dict[int, tuple[int, int]]:
        """Axis min/max from the kernel; a node that cannot answer (FIFO) keeps the config's."""
        ranges: dict[int, tuple[int, int]] = {}
        for code in (self.config.evdev_axis_linear_code, self.config.evdev_axis_angular_code):
            try:
                info = fcntl.ioctl(fd, _eviocgabs(code), bytes(_ABSINFO.size))
            except OSError:
                continue
            _value, minimum, maximum, *_ = _ABSINFO.unpack(info)
            if maximum > minimum:
                ranges[code] = (minimum, maximum)
        return ranges

    def _lose(self, fd: int, reason: str, had_data: bool) -> None:
        os.close(fd)
        with self._lock:
            self._mapper.disconnect()
        if had_data:
            self.losses += 1
            log.warning("teleop.device_lost", device=self.path, reason=reason)

    def _run(self) -> None:
        while not self._stop.is_set():
            fd = self._open()
            if fd is None:
                self._stop.wait(self.config.reopen_interval_s)
                continue
            self._read_until_lost(fd)
            if not self._stop.is_set():
                self._stop.wait(self.config.reopen_interval_s)

    def _read_until_lost(self, fd: int) -> None:
        had_data = False
        while not self._stop.is_set():
            ready, _, _ = select.select([fd], [], [], POLL_S)
            if not ready:
                continue
            try:
                chunk = os.read(fd, READ_BYTES)
            except BlockingIOError:
                continue
            except OSError as exc:  # ENODEV when unplugged
                self._lose(fd, errno.errorcode.get(exc.errno or 0, str(exc)), had_data)
                return
            if not chunk:
                self._lose(fd, "eof", had_data)
                return
            had_data = True
            now_s = self.clock.monotonic()
            events = self._codec.feed(chunk)
            with self._lock:
                for event in events:
                    if isinstance(self._codec, EvdevCodec):
                        self._mapper.on_evdev(event, now_s)  # type: ignore[arg-type]
                    else:
                        self._mapper.on_js(event, now_s)  # type: ignore[arg-type]
        os.close(fd)

class KeyboardInput(_MappedInput[KeyboardMapper]):
    """Keys from a terminal file descriptor (default: stdin)."""

    def __init__(self, config: TeleopConfig, clock: Clock, fd: int = 0):
        super().__init__(clock, "teleop-keyboard")
        if not os.isatty(fd):
            raise InputError("teleop keyboard mode needs a terminal on stdin "
                             "(capture.teleop.input: keyboard)")
        self.config = config
        self.fd = fd
        self._codec = KeyboardCodec()
        self._mapper = KeyboardMapper()
        self._saved: list[Any] | None = None

    def start(self) -> Self:
        import termios
        import tty

        self._saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd, termios.TCSANOW)
        return super().start()

    def close(self) -> None:
        super().close()
        if self._saved is not None:
            import termios

            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            self._saved = None

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.fd], [], [], POLL_S)
            if not ready:
                continue
            try:
                chunk = os.read(self.fd, READ_BYTES)
            except OSError:
                chunk = b""
            if not chunk:  # the terminal went away (SSH dropped)
                with self._lock:
                    self._mapper.disconnect()
                log.warning("teleop.keyboard_lost")
                return
            now_s = self.clock.monotonic()
            with self._lock:
                for key, turbo in self._codec.feed(chunk):
                    self._mapper.on_key(key, turbo, now_s)

def open_teleop_input(config: TeleopConfig, clock: Clock) -> TeleopInput:
    """The configured input, not yet started."""
    if config.input == "keyboard":
        return KeyboardInput(config, clock)
    return GamepadInput(config, clock, evdev=config.input == "evdev")
