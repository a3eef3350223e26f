"""Horizon over a serial port: the transport layer of the A200 driver.

:class:`HorizonLink` owns one ``serial.serial_for_url`` port (115200 8N1, raw, no flow
control; spec §1) and a reader thread that feeds :class:`~drivers.husky.horizon.HorizonParser`.
Data frames go to the ``on_data`` listener; ACKs wake the one outstanding :meth:`send` (one
command in flight at a time, as husky_base does; spec §8). ``send`` retransmits after
``ack_timeout_s`` up to ``ack_retries`` times, retries a bad-checksum NAK at once (spec §4.2:
husky_base's ``Message.send`` does; waiting out the ACK timeout would stall the command
stream 200 ms for one flipped bit), and raises :class:`HorizonNakError` for any other NAK.
A bad-checksum NAK answers the outstanding send whatever type it echoes: the MCU cannot know
the type of a frame whose checksum failed (the fake echoes 0), so ``ack_match: type`` must not
treat it as a stray ACK. Any I/O error drops the port (``connected`` goes
False); the owner decides when to :meth:`open` it again. pyserial exceptions become
:class:`~drivers.errors.TransportError` here and nowhere else.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import serial
import structlog

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.errors import DeviceTimeoutError, ProtocolError, TransportError
from drivers.husky.horizon import HorizonFrame, HorizonParser
from drivers.husky.horizon_messages import Ack, AckResult, McuMessage, Request, decode_mcu_frame, message_name

__all__ = ["DataListener", "HorizonLink", "HorizonNakError", "LinkCounters", "LinkSettings"]

log = structlog.get_logger(__name__)

#: called on the reader thread for every decoded data frame: (frame, message, t_mono_s)
DataListener = Callable[[HorizonFrame, McuMessage, float], None]


class HorizonNakError(ProtocolError):
    """The MCU answered with a non-zero ACK result."""

    def __init__(self, msg_type: int, result: AckResult):
        self.msg_type = msg_type
        self.result = result
        super().__init__(f"{message_name(msg_type)} ({msg_type:#06x}) refused by the MCU: {result!r}")


@dataclass(frozen=True)
class LinkSettings:
    baudrate: int = 115200
    ack_timeout_s: float = 0.2
    ack_retries: int = 3
    #: "type": an ACK must echo the TYPE it acknowledges (Python client; firmware side
    #: INFERRED); "any": any non-data frame acknowledges the outstanding send (husky_base)
    ack_match: Literal["type", "any"] = "type"
    read_timeout_s: float = 0.02
    #: with bytes pending and the line quiet this long, the parser drops one byte and rescans
    quiet_resync_s: float = 0.05


@dataclass
class LinkCounters:
    frames_sent: int = 0
    retransmits: int = 0
    acks: int = 0
    naks: int = 0
    stray_acks: int = 0
    bad_payloads: int = 0
    disconnects: int = 0


class _Pending:
    def __init__(self, msg_type: int):
        self.msg_type = msg_type
        self.event = threading.Event()
        self.ack: Ack | None = None


class HorizonLink:
    """One Horizon serial link. Thread-safe; ``open``/``close`` may be repeated."""

    def __init__(self, url: str, on_data: DataListener, *, settings: LinkSettings | None = None,
                 clock: Clock = SYSTEM_CLOCK):
        self.url = url
        self.settings = settings or LinkSettings()
        self.clock = clock
        self.counters = LinkCounters()
        self.parser = HorizonParser()
        self._on_data = on_data
        self._port: Any = None
        self._reader: threading.Thread | None = None
        self._stop = threading.Event()
        self._state_lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._pending: _Pending | None = None
        self._waiters: dict[int, list[threading.Event]] = {}
        self.last_rx_t_s = float("-inf")

    @property
    def connected(self) -> bool:
        return self._port is not None

    # -- lifecycle ---------------------------------------------------------------------------
    def open(self) -> None:
        """Open the port and start the reader; raises :class:`TransportError`."""
        self.close()
        try:
            port = serial.serial_for_url(
                self.url, baudrate=self.settings.baudrate, bytesize=serial.EIGHTBITS,
                parity=serial.PARITY_NONE, stopbits=serial.STOPBITS_ONE, xonxoff=False, rtscts=False,
                dsrdtr=False, timeout=self.settings.read_timeout_s, write_timeout=1.0)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise TransportError(f"{self.url}: cannot open: {exc}") from exc
        self.parser = HorizonParser(counters=self.parser.counters)
        self._stop.clear()
        with self._state_lock:
            self._port = port
        self._reader = threading.Thread(target=self._read_loop, args=(port,), name="horizon-reader", daemon=True)
        self._reader.start()
        log.info("horizon.opened", url=self.url)

    def close(self) -> None:
        """Stop the reader and close the port (idempotent)."""
        self._stop.set()
        port = self._drop_port()
        if port is not None:
            try:
                port.cancel_read()
            except Exception:  # cancel is best effort; close below still runs
                log.debug("horizon.cancel_read_failed", url=self.url)
        reader, self._reader = self._reader, None
        if reader is not None and reader is not threading.current_thread():
            reader.join(timeout=2.0)
        if port is not None:
            try:
                port.close()
            except Exception as exc:  # a vanished device may fail to close; it is gone anyway
                log.debug("horizon.close_failed", url=self.url, error=str(exc))

    def _drop_port(self) -> Any:
        with self._state_lock:
            port, self._port = self._port, None
            pending = self._pending
        if pending is not None:
            pending.event.set()
        return port

    def _lost(self, port: Any, exc: BaseException) -> None:
        with self._state_lock:
            if self._port is not port:
                return
        self.counters.disconnects += 1
        log.warning("horizon.disconnected", url=self.url, error=str(exc))
        self._drop_port()
        try:
            port.close()
        except Exception as close_exc:  # the device is gone; closing may fail too
            log.debug("horizon.close_failed", url=self.url, error=str(close_exc))

    # -- receive -----------------------------------------------------------------------------
    def _read_loop(self, port: Any) -> None:
        quiet_since_s: float | None = None
        while not self._stop.is_set():
            try:
                chunk = port.read(max(1, port.in_waiting))
            except Exception as exc:  # pyserial raises SerialException, OSError or TypeError on unplug
                if not self._stop.is_set():
                    self._lost(port, exc)
                return
            now_s = self.clock.monotonic()
            if chunk:
                quiet_since_s = None
                self._dispatch(self.parser.feed(chunk), now_s)
            elif self.parser.pending:
                quiet_since_s = now_s if quiet_since_s is None else quiet_since_s
                if now_s - quiet_since_s >= self.settings.quiet_resync_s:
                    self._dispatch(self.parser.resync(), now_s)
                    quiet_since_s = None

    def _dispatch(self, frames: list[HorizonFrame], now_s: float) -> None:
        for frame in frames:
            self.last_rx_t_s = now_s
            try:
                message = decode_mcu_frame(frame)
            except ProtocolError as exc:
                self.counters.bad_payloads += 1
                log.debug("horizon.bad_payload", type=frame.msg_type, error=str(exc))
                continue
            if isinstance(message, Ack):
                self._on_ack(message)
                continue
            with self._state_lock:
                waiters = self._waiters.pop(frame.msg_type, [])
            for event in waiters:
                event.set()
            try:
                self._on_data(frame, message, now_s)
            except Exception:
                log.exception("horizon.listener_failed", type=frame.msg_type)

    def _on_ack(self, ack: Ack) -> None:
        with self._state_lock:
            pending = self._pending
            matches = pending is not None and (
                self.settings.ack_match == "any" or ack.acked_type == pending.msg_type
                or ack.result == AckResult.BAD_CHECKSUM)
            if pending is not None and matches and pending.ack is None:
                pending.ack = ack
                pending.event.set()
                return
        self.counters.stray_acks += 1
        log.debug("horizon.stray_ack", acked_type=ack.acked_type,
                  pending=None if pending is None else pending.msg_type)

    # -- send --------------------------------------------------------------------------------
    def write_raw(self, data: bytes) -> None:
        """Write bytes as they are (no ACK handling); raises :class:`TransportError`."""
        port = self._port
        if port is None:
            raise TransportError(f"{self.url}: not connected")
        try:
            port.write(data)
        except Exception as exc:  # SerialException / SerialTimeoutException / OSError
            self._lost(port, exc)
            raise TransportError(f"{self.url}: write failed: {exc}") from exc

    def send(self, frame: HorizonFrame) -> Ack:
        """Send ``frame`` (FLAGS 0) and wait for its ACK; see the module docstring for the
        retry policy. Raises :class:`DeviceTimeoutError`, :class:`HorizonNakError` or
        :class:`TransportError`."""
        data = frame.encode()
        attempts = self.settings.ack_retries + 1
        checksum_naks = 0
        with self._send_lock:
            for attempt in range(attempts):
                pending = _Pending(frame.msg_type)
                with self._state_lock:
                    self._pending = pending
                try:
                    self.write_raw(data)
                    self.counters.frames_sent += 1
                    if attempt:
                        self.counters.retransmits += 1
                    pending.event.wait(self.settings.ack_timeout_s)
                finally:
                    with self._state_lock:
                        self._pending = None
                ack = pending.ack
                if ack is None:
                    if self._port is None:
                        raise TransportError(f"{self.url}: disconnected while waiting for an ACK")
                    continue
                if ack.ok:
                    self.counters.acks += 1
                    return ack
                self.counters.naks += 1
                if ack.result != AckResult.BAD_CHECKSUM:
                    raise HorizonNakError(frame.msg_type, ack.result)
                checksum_naks += 1
                log.debug("horizon.checksum_nak", type=frame.msg_type, attempt=attempt + 1)
                # the loop retransmits at once: the NAK was the answer, there is nothing to wait for
        if checksum_naks:
            # line noise, not a refusal: a timeout-like error, so the owner reconnects and retries
            raise DeviceTimeoutError(f"{self.url}: {message_name(frame.msg_type)} not accepted after {attempts} "
                                     f"transmissions ({checksum_naks} bad-checksum NAKs)")
        hint = "" if self.settings.ack_match == "any" else " (firmware not echoing the type? set ack_match=any)"
        raise DeviceTimeoutError(f"{self.url}: {message_name(frame.msg_type)} unacknowledged after "
                                 f"{attempts} transmissions{hint}")

    def request(self, data_type: int, frequency_hz: int) -> None:
        """Subscribe (1..0xFFFE Hz) or unsubscribe (0xFFFF) ``data_type``."""
        self.send(Request(data_type, frequency_hz).frame())

    def request_once(self, data_type: int, timeout_s: float) -> None:
        """One-shot request; returns once a ``data_type`` frame has reached the listener."""
        event = threading.Event()
        with self._state_lock:
            self._waiters.setdefault(data_type, []).append(event)
        try:
            self.send(Request(data_type, 0).frame())
            if not event.wait(timeout_s):
                raise DeviceTimeoutError(f"{self.url}: no {message_name(data_type)} within {timeout_s:.2f} s")
        finally:
            with self._state_lock:
                waiters = self._waiters.get(data_type, [])
                if event in waiters:
                    waiters.remove(event)
