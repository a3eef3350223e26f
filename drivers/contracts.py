"""The three device contracts (DESIGN.md §3). Each base class owns the public behaviour —
the safety rules live here once — and a backend implements a few abstract hooks.

- :class:`Base`: the command latch (timeout to zero, e-stop latch) is shared; backends push
  :meth:`Base.current_command` to the wire, usually from a :class:`CommandPump`.
- :class:`Beacon`: listeners and ``latest(max_age_s)``; backends call :meth:`Beacon._publish`.
- :class:`Camera`: ``read(timeout_s)`` wraps the backend's ``_grab``.
"""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from collections.abc import Callable
from types import TracebackType
from typing import Self

import structlog

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.errors import DeviceTimeoutError, EStopLatchedError
from drivers.types import (
    ZERO_COMMAND,
    BaseStatus,
    BeaconFix,
    Frame,
    ImuSample,
    Odometry,
    VelocityCommand,
)

__all__ = ["Base", "Beacon", "BeaconListener", "Camera", "CommandPump"]

log = structlog.get_logger(__name__)

DEFAULT_CMD_TIMEOUT_S = 0.25


class _Closable(ABC):
    """Idempotent close and context-manager support."""

    _closed: bool = False

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._close()

    @property
    def closed(self) -> bool:
        return self._closed

    @abstractmethod
    def _close(self) -> None: ...

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class Base(_Closable):
    """A mobile base driven by body velocity.

    Safety rules owned here (DESIGN.md §8): a command older than ``cmd_timeout_s`` reads as
    zero; an e-stop (reported by the hardware through :meth:`_latch_estop`, or requested by the
    operator through :meth:`request_estop`) is latched, :meth:`set_velocity` then raises
    :class:`EStopLatchedError` until :meth:`release_estop`, and release never resumes the old
    command; :meth:`close` zeroes the base before the backend lets go of it.
    """

    def __init__(self, *, cmd_timeout_s: float = DEFAULT_CMD_TIMEOUT_S, clock: Clock = SYSTEM_CLOCK):
        if cmd_timeout_s <= 0:
            raise ValueError(f"cmd_timeout_s must be > 0, got {cmd_timeout_s}")
        self.cmd_timeout_s = cmd_timeout_s
        self.clock = clock
        self._cmd_lock = threading.Lock()
        self._command = ZERO_COMMAND
        self._command_t_s = float("-inf")
        self._estop_reason: str | None = None
        #: the :class:`CommandPump` re-sending this base's command, where the backend has one
        #: (diagnostics and tests: its period, cycles and write errors); set by the pump
        self.command_pump: CommandPump | None = None

    # -- public API -------------------------------------------------------------------------
    def set_velocity(self, linear_mps: float, angular_radps: float) -> None:
        """Command a body velocity; it holds for ``cmd_timeout_s`` unless renewed."""
        command = VelocityCommand(float(linear_mps), float(angular_radps))
        with self._cmd_lock:
            if self._estop_reason is not None and not command.is_zero:
                raise EStopLatchedError(f"e-stop latched ({self._estop_reason}); release it first")
            self._command = command
            self._command_t_s = self.clock.monotonic()
        self._on_command(command)

    def stop(self) -> None:
        """Command zero now (always allowed, also while latched)."""
        with self._cmd_lock:
            self._command = ZERO_COMMAND
            self._command_t_s = self.clock.monotonic()
        self._on_command(ZERO_COMMAND)

    def current_command(self) -> VelocityCommand:
        """What the wire must carry now: zero when latched, closed or timed out."""
        with self._cmd_lock:
            if self._closed or self._estop_reason is not None:
                return ZERO_COMMAND
            if self.clock.monotonic() - self._command_t_s > self.cmd_timeout_s:
                return ZERO_COMMAND
            return self._command

    def request_estop(self, reason: str = "operator") -> None:
        """Operator e-stop: latch and zero."""
        self._latch_estop(reason)

    def release_estop(self) -> None:
        """Release the latch. The base stays at zero until a *new* command arrives."""
        with self._cmd_lock:
            if self._estop_reason is None:
                return
            log.warning("base.estop_released", reason=self._estop_reason)
            self._estop_reason = None
            self._command = ZERO_COMMAND
            self._command_t_s = self.clock.monotonic()
        self._on_command(ZERO_COMMAND)

    @property
    def estop_latched(self) -> bool:
        return self._estop_reason is not None

    @property
    def estop_reason(self) -> str | None:
        return self._estop_reason

    def info(self) -> dict[str, object]:
        """Identity of the base for people and logs (model, serial, firmware, port...);
        backends add what they know. Never drives anything."""
        return {"backend": type(self).__name__}

    def motor_currents_a(self) -> tuple[float, ...] | None:
        """Drive-motor currents where the hardware reports them (optional contact evidence);
        ``None`` when it does not."""
        return None

    def odometry_fresh(self, max_age_s: float) -> Odometry | None:
        """The latest odometry, or ``None`` if it is older than ``max_age_s``."""
        odom = self.odometry()
        if self.clock.monotonic() - odom.t_mono_s > max_age_s:
            return None
        return odom

    def close(self) -> None:
        if self._closed:
            return
        try:
            self.stop()
        finally:
            super().close()

    # -- for backends -----------------------------------------------------------------------
    def _latch_estop(self, reason: str) -> None:
        with self._cmd_lock:
            first = self._estop_reason is None
            if first:
                self._estop_reason = reason
            self._command = ZERO_COMMAND
            self._command_t_s = self.clock.monotonic()
        if first:
            log.warning("base.estop_latched", reason=reason)
        self._on_command(ZERO_COMMAND)

    def _on_command(self, command: VelocityCommand) -> None:
        """Called after every new command; backends may send it at once to cut latency."""

    @abstractmethod
    def odometry(self) -> Odometry:
        """Pose integrated from the wheels; ``t_mono_s`` is the time of the last reading."""

    @abstractmethod
    def status(self) -> BaseStatus:
        """Health flags, battery and the e-stop latch."""


class CommandPump:
    """Re-sends ``base.current_command()`` through ``write`` at ``rate_hz`` on a thread.

    Hardware backends use it so the wire carries a command every cycle (spec: 10–20 Hz at all
    times, zeros when idle) and a silent caller is zeroed within one cycle of the timeout.
    """

    def __init__(
        self,
        base: Base,
        write: Callable[[VelocityCommand], None],
        *,
        rate_hz: float = 20.0,
        name: str = "command-pump",
    ):
        if rate_hz < 10.0:
            raise ValueError(f"rate_hz must be >= 10 (safety), got {rate_hz}")
        self._base = base
        base.command_pump = self
        self._write = write
        self.period_s = 1.0 / rate_hz
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.cycles = 0
        self.write_errors = 0

    def start(self) -> None:
        self._thread.start()

    def kick(self) -> None:
        """Send now instead of waiting for the next cycle."""
        self._wake.set()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._write(self._base.current_command())
            except Exception as exc:  # the pump must keep running through a disconnect
                self.write_errors += 1
                if self.write_errors == 1 or self.write_errors % 100 == 0:
                    log.warning("base.command_write_failed", error=str(exc), count=self.write_errors)
            self.cycles += 1
            self._wake.wait(self.period_s)
            self._wake.clear()

    def stop(self, *, final: VelocityCommand | None = ZERO_COMMAND) -> None:
        """Stop the thread; write ``final`` (zero by default) once more from the caller."""
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        if final is not None:
            self._write(final)


BeaconListener = Callable[[BeaconFix | ImuSample], None]


class Beacon(_Closable):
    """A positioning source. Backends decode on their own thread and call :meth:`_publish`."""

    def __init__(self, *, address: int | None = None, clock: Clock = SYSTEM_CLOCK):
        self.address = address
        self.clock = clock
        self._listeners: list[BeaconListener] = []
        self._latest: dict[int, BeaconFix] = {}
        self._lock = threading.Lock()

    def add_listener(self, listener: BeaconListener) -> None:
        with self._lock:
            self._listeners.append(listener)

    def remove_listener(self, listener: BeaconListener) -> None:
        with self._lock:
            self._listeners.remove(listener)

    def latest(self, max_age_s: float, address: int | None = None) -> BeaconFix | None:
        """Newest *valid* fix of ``address`` (default: the configured one, else any), or
        ``None`` when there is none younger than ``max_age_s`` — never an old value."""
        wanted = self.address if address is None else address
        now_s = self.clock.monotonic()
        with self._lock:
            if wanted is not None:
                candidates = [self._latest[wanted]] if wanted in self._latest else []
            else:
                candidates = list(self._latest.values())
        fresh = [f for f in candidates if now_s - f.t_mono_s <= max_age_s]
        return max(fresh, key=lambda f: f.t_mono_s) if fresh else None

    def addresses(self) -> list[int]:
        with self._lock:
            return sorted(self._latest)

    def _publish(self, packet: BeaconFix | ImuSample) -> None:
        with self._lock:
            if isinstance(packet, BeaconFix) and packet.valid:
                self._latest[packet.address] = packet
            listeners = list(self._listeners)
        for listener in listeners:
            try:
                listener(packet)
            except Exception:
                log.exception("beacon.listener_failed", listener=repr(listener))


class Camera(_Closable):
    """A camera. :meth:`read` returns the newest frame; backends implement :meth:`_grab`."""

    def __init__(self, *, clock: Clock = SYSTEM_CLOCK):
        self.clock = clock
        self.frames_read = 0
        self.frames_dropped = 0

    def read(self, timeout_s: float = 1.0) -> Frame:
        """The newest frame; raises :class:`DeviceTimeoutError` if none came in ``timeout_s``."""
        frame = self._grab(timeout_s)
        if frame is None:
            raise DeviceTimeoutError(f"{type(self).__name__}: no frame within {timeout_s:.2f} s")
        self.frames_read += 1
        return frame

    @abstractmethod
    def _grab(self, timeout_s: float) -> Frame | None:
        """Return the newest frame, or ``None`` after ``timeout_s`` without one."""
