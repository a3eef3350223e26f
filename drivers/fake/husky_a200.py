"""A fake Husky A200 MCU speaking Horizon on a pseudo-terminal (spec §10).

The driver under test opens :attr:`FakeA200.path` with ``serial.serial_for_url`` like the
real ``/dev/prolific``; the fake runs one thread on the master side that decodes host frames
with the same codec, ACKs them (type and timestamp echoed), answers one-shot requests, streams
subscriptions at the requested rates, runs a plant model so the encoders follow the commanded
speeds, and stops the wheels by itself when commands stop (its own watchdog, TIMEOUT flag).

Use::

    with FakeA200(link_path=tmp_path / "husky") as mcu:
        base = A200Base(mcu.path)
        ...
        mcu.estop = True                      # MCU reports E-STOP, wheels forced to zero
        mcu.lockout = mcu.no_battery = mcu.current_limit = True   # the other safety bits
        mcu.faults.drop_acks = True           # fault switches: drivers.fake.a200_faults
        mcu.wait_for_command(lambda c: c.left_mps == 0.0, timeout_s=1.0)
        mcu.unplug(); mcu.replug()            # USB adapter pulled and put back

Motion model: pass ``motion=callable`` (``(WheelTarget, dt_s) -> WheelMotion``, see
:mod:`drivers.fake.a200_plant`); the default, :class:`~drivers.fake.a200_plant.SlewMotion`,
slews each side toward the target; the simulated world's plant reports the simulated robot's
wheels.

Observation: :meth:`host_frames`, :meth:`wheel_commands`, :meth:`wait_for_command`,
:attr:`travel_m`, :attr:`subscriptions`. Set ``record_tx=True`` to keep every byte the fake
wrote in :attr:`tx_bytes` (a raw capture for ``huskyloc decode horizon``).
"""

from __future__ import annotations

import collections
import contextlib
import os
import random
import select
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.errors import ProtocolError
from drivers.fake.a200_faults import FakeA200Faults, garble
from drivers.fake.a200_plant import MotionModel, SlewMotion, WheelPlant, WheelTarget, signed_i32, wrap_i32
from drivers.fake.pty import PtyPair
from drivers.husky.horizon import HorizonFrame, HorizonParser
from drivers.husky.horizon_messages import (
    FREQ_UNSUBSCRIBE,
    AckResult,
    DataMessage,
    DiffWheelSpeeds,
    Echo,
    Encoders,
    FirmwareInfo,
    MaxAccel,
    MaxSpeed,
    MessageType,
    PlatformInfo,
    PlatformName,
    PowerSystem,
    Request,
    SafetyFlag,
    SafetySystem,
    SystemStatus,
    ack_frame,
    data_frame,
    decode_host_frame,
)

__all__ = ["FakeA200"]


@dataclass
class _Subscription:
    period_s: float
    due_s: float


class FakeA200:
    """The fake MCU. Starts its thread on construction; :meth:`close` stops it."""

    def __init__(self, *, link_path: str | Path | None = None, clock: Clock = SYSTEM_CLOCK,
                 motion: MotionModel | None = None, watchdog_s: float = 0.5, max_frequency_hz: int = 100,
                 model: str = "A200", serial_number: int = 4242, initial_travel_mm: tuple[int, int] = (0, 0),
                 battery_v: float = 25.6, tick_hz: float = 200.0, record_tx: bool = False, seed: int = 0):
        self.pty = PtyPair(link_path)
        self.clock = clock
        self.motion: MotionModel = motion if motion is not None else SlewMotion()
        self.watchdog_s = watchdog_s
        self.max_frequency_hz = max_frequency_hz
        self.model, self.serial_number, self.battery_v = model, serial_number, battery_v
        self.faults = FakeA200Faults()
        self.estop = False
        self.lockout = False
        self.no_battery = False
        self.current_limit = False
        self.record_tx = record_tx
        self.tx_bytes = bytearray()
        self.max_speed_mps = 1.0
        self.max_accel_mps2 = 5.0
        self.tx_dropped_bytes = 0
        self._rng = random.Random(seed)
        self._tick_s = 1.0 / tick_hz
        self._t0_s = clock.monotonic()
        self._plant = WheelPlant(travel_mm=[wrap_i32(t) for t in initial_travel_mm])
        self._command: DiffWheelSpeeds | None = None
        self._command_t_s = float("-inf")
        self._subs: dict[int, _Subscription] = {}
        self._delayed: list[tuple[float, HorizonFrame]] = []
        self._parser = HorizonParser()
        self._log: collections.deque[tuple[float, HorizonFrame]] = collections.deque(maxlen=20000)
        self._cond = threading.Condition()
        self._requests: collections.deque[str] = collections.deque()
        self._done = threading.Event()
        self._stop = threading.Event()
        self._prepare_master()
        self._thread = threading.Thread(target=self._run, name="fake-a200", daemon=True)
        self._thread.start()

    # -- public: lifecycle and switches --------------------------------------------------------
    @property
    def path(self) -> str:
        return self.pty.path

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.pty.close()

    def __enter__(self) -> FakeA200:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def unplug(self) -> None:
        """Close both pty ends (USB unplug); the MCU itself keeps its state."""
        self._call("unplug")

    def replug(self) -> None:
        """A fresh pty behind the same link path (the device came back)."""
        self._call("replug")

    def _call(self, what: str) -> None:
        self._done.clear()
        self._requests.append(what)
        if not self._done.wait(2.0):
            raise TimeoutError(f"fake A200 did not {what}")

    # -- public: observation -------------------------------------------------------------------
    def host_frames(self) -> list[tuple[float, HorizonFrame]]:
        """Every valid frame the host sent, with the fake's clock time it arrived."""
        with self._cond:
            return list(self._log)

    def wheel_commands(self, since_s: float = float("-inf")) -> list[tuple[float, DiffWheelSpeeds]]:
        out = []
        for t_s, frame in self.host_frames():
            if frame.msg_type == MessageType.SET_DIFF_WHEEL_SPEEDS and t_s >= since_s:
                with contextlib.suppress(ProtocolError):
                    out.append((t_s, DiffWheelSpeeds.decode(frame.payload)))
        return out

    def wait_for_command(self, predicate: Callable[[DiffWheelSpeeds], bool], timeout_s: float,
                         since_s: float | None = None) -> tuple[float, DiffWheelSpeeds] | None:
        """The first wheel command at or after ``since_s`` (default: now) that satisfies
        ``predicate``, waiting up to ``timeout_s``; None if none came."""
        start_s = self.clock.monotonic() if since_s is None else since_s
        deadline_s = self.clock.monotonic() + timeout_s
        with self._cond:
            while True:
                for t_s, command in self.wheel_commands(start_s):
                    if predicate(command):
                        return t_s, command
                remaining_s = deadline_s - self.clock.monotonic()
                if remaining_s <= 0:
                    return None
                self._cond.wait(min(remaining_s, 0.05))

    @property
    def travel_m(self) -> tuple[float, float]:
        left, right = self._plant.travel_mm
        return signed_i32(left) / 1000.0, signed_i32(right) / 1000.0

    @property
    def subscriptions(self) -> dict[int, float]:
        """Data type -> subscribed rate in Hz."""
        return {t: 1.0 / s.period_s for t, s in list(self._subs.items())}

    @property
    def safety_flags(self) -> int:
        flags = SafetyFlag.NONE
        if self.clock.monotonic() - self._command_t_s > self.watchdog_s:
            flags |= SafetyFlag.TIMEOUT
        if self.lockout:
            flags |= SafetyFlag.LOCKOUT
        if self.estop:
            flags |= SafetyFlag.ESTOP
        if self.no_battery:
            flags |= SafetyFlag.NO_BATTERY
        if self.current_limit:
            flags |= SafetyFlag.CURRENT_LIMIT
        return int(flags)

    # -- the thread ----------------------------------------------------------------------------
    def _prepare_master(self) -> None:
        if self.pty.master_fd >= 0:
            os.set_blocking(self.pty.master_fd, False)

    def _run(self) -> None:
        last_s = self.clock.monotonic()
        while not self._stop.is_set():
            self._serve_requests()
            self._receive(self._tick_s)
            now_s = self.clock.monotonic()
            self._step_plant(now_s - last_s, now_s)
            last_s = now_s
            self._flush_delayed(now_s)
            self._stream(now_s)

    def _serve_requests(self) -> None:
        while self._requests:
            what = self._requests.popleft()
            if what == "unplug":
                self.pty.hang_up()
            else:
                self.pty.reopen()
                self._prepare_master()
            self._parser = HorizonParser()
            self._done.set()

    def _receive(self, timeout_s: float) -> None:
        fd = self.pty.master_fd
        if fd < 0:
            self._stop.wait(timeout_s)
            return
        ready, _, _ = select.select([fd], [], [], timeout_s)
        if not ready:
            return
        try:
            data = os.read(fd, 4096)
        except BlockingIOError:
            return
        except OSError:  # no slave open: nothing to read until someone opens it
            self._stop.wait(timeout_s)
            return
        if self.faults.silent:
            return
        bad_crc_before = self._parser.counters.bad_crc
        frames = self._parser.feed(data)
        bad_crc = self._parser.counters.bad_crc - bad_crc_before
        while frames and self.faults.corrupt_rx_frames > 0:
            self.faults.corrupt_rx_frames -= 1
            frames, bad_crc = frames[1:], bad_crc + 1
        now_s = self.clock.monotonic()
        with self._cond:
            self._log.extend((now_s, f) for f in frames)
            self._cond.notify_all()
        if self.faults.nak_bad_crc and bad_crc:
            self._send_ack(HorizonFrame(0), AckResult.BAD_CHECKSUM, now_s)
        for frame in frames:
            self._handle(frame, now_s)

    def _handle(self, frame: HorizonFrame, now_s: float) -> None:
        try:
            message = decode_host_frame(frame)
        except ProtocolError:
            self._send_ack(frame, AckResult.BAD_FORMAT, now_s)
            return
        if isinstance(message, DiffWheelSpeeds):
            self._command, self._command_t_s = message, now_s
        elif isinstance(message, MaxSpeed):
            self.max_speed_mps = max(0.0, min(message.forward, message.reverse))
        elif isinstance(message, MaxAccel):
            self.max_accel_mps2 = max(0.0, min(message.forward, message.reverse))
        elif isinstance(message, Request):
            self._handle_request(frame, message, now_s)
            return
        else:
            self._send_ack(frame, AckResult.BAD_TYPE, now_s)
            return
        self._send_ack(frame, AckResult.OK, now_s)

    def _handle_request(self, frame: HorizonFrame, request: Request, now_s: float) -> None:
        if self._data(request.data_type) is None:
            self._send_ack(frame, AckResult.BAD_TYPE, now_s)
            return
        freq = request.frequency_hz
        if freq == FREQ_UNSUBSCRIBE:
            self._subs.pop(request.data_type, None)
        elif freq > self.max_frequency_hz:
            self._send_ack(frame, AckResult.FREQUENCY_TOO_HIGH, now_s)
            return
        elif freq > 0:
            self._subs[request.data_type] = _Subscription(1.0 / freq, now_s)
        if freq == 0 and self.faults.data_before_ack:
            self._send_data(request.data_type, now_s)
            self._send_ack(frame, AckResult.OK, now_s)
            return
        self._send_ack(frame, AckResult.OK, now_s)
        if freq == 0:
            self._send_data(request.data_type, now_s)

    def _target(self, now_s: float) -> WheelTarget:
        command = self._command
        stopped = self.estop or self.lockout or now_s - self._command_t_s > self.watchdog_s
        if command is None or stopped:
            return WheelTarget(0.0, 0.0, self.max_accel_mps2)
        limit = self.max_speed_mps
        accel = min(max(abs(command.left_accel_mps2), abs(command.right_accel_mps2)), self.max_accel_mps2)
        return WheelTarget(max(-limit, min(limit, command.left_mps)), max(-limit, min(limit, command.right_mps)),
                           accel)

    def _step_plant(self, dt_s: float, now_s: float) -> None:
        if dt_s <= 0:
            return
        self._plant.advance(self.motion(self._target(now_s), dt_s))

    def _stream(self, now_s: float) -> None:
        if self.faults.silent:
            return
        for data_type, sub in list(self._subs.items()):
            if now_s >= sub.due_s:
                # keep the schedule's phase, but never burst to catch up after a stall
                sub.due_s = max(sub.due_s + sub.period_s, now_s)
                self._send_data(data_type, now_s)

    # -- what the fake says --------------------------------------------------------------------
    def _data(self, data_type: int) -> DataMessage | DiffWheelSpeeds | None:
        plant = self._plant
        if data_type == MessageType.DATA_ENCODER:
            return Encoders(tuple(signed_i32(t) for t in plant.travel_mm),
                            tuple(int(s * 1000.0) for s in plant.speed_mps))
        if data_type == MessageType.DATA_SAFETY_SYSTEM:
            return SafetySystem(self.safety_flags)
        if data_type == MessageType.DATA_SYSTEM_STATUS:
            uptime_ms = int((self.clock.monotonic() - self._t0_s) * 1000.0)
            driver_a = tuple(0.5 + 4.0 * abs(s) for s in plant.speed_mps)
            return SystemStatus(uptime_ms, (self.battery_v, self.battery_v - 0.2, self.battery_v - 0.2),
                                (1.2, *driver_a), (31.5, 32.0, 29.25, 30.0))
        if data_type == MessageType.DATA_POWER_SYSTEM:
            description = 0x01 if self.no_battery else 0xC1  # present + in use, lead-acid
            return PowerSystem((0.0 if self.no_battery else 0.87,), (400,), (description,))
        if data_type == MessageType.DATA_DIFF_WHEEL_SPEEDS:
            target = self._target(self.clock.monotonic())
            return DiffWheelSpeeds(target.left_mps, target.right_mps, target.accel_mps2, target.accel_mps2)
        simple: dict[int, DataMessage] = {
            MessageType.DATA_ECHO: Echo(),
            MessageType.DATA_PLATFORM_INFO: PlatformInfo(self.model, 1, self.serial_number),
            MessageType.DATA_PLATFORM_NAME: PlatformName("fake-husky"),
            MessageType.DATA_FIRMWARE_INFO: FirmwareInfo(1, 2, 1, 0, (24 << 21) | (6 << 17) | (1 << 11)),
        }
        return simple.get(data_type)

    def _send_data(self, data_type: int, now_s: float) -> None:
        message = self._data(data_type)
        if message is not None:
            stamp_ms = int((now_s - self._t0_s) * 1000.0)
            self._write_frame(data_frame(message, stamp_ms))

    def _send_ack(self, acked: HorizonFrame, result: AckResult, now_s: float) -> None:
        if self.faults.drop_acks:
            return
        frame = ack_frame(acked, result)
        copies = 2 if self.faults.duplicate_acks else 1
        for _ in range(copies):
            if self.faults.ack_delay_s > 0:
                self._delayed.append((now_s + self.faults.ack_delay_s, frame))
            else:
                self._write_frame(frame)

    def _flush_delayed(self, now_s: float) -> None:
        due = [f for t, f in self._delayed if t <= now_s]
        self._delayed = [(t, f) for t, f in self._delayed if t > now_s]
        for frame in due:
            self._write_frame(frame)

    def _write_frame(self, frame: HorizonFrame) -> None:
        data = garble(frame.encode(), self.faults, self._rng)
        if self.faults.byte_at_a_time:
            for byte in data:
                self._write(bytes([byte]))
        else:
            self._write(bytes(data))

    def _write(self, data: bytes) -> None:
        if self.record_tx:
            self.tx_bytes += data
        fd = self.pty.master_fd
        if fd < 0:
            self.tx_dropped_bytes += len(data)
            return
        try:
            written = os.write(fd, data)
        except OSError:  # buffer full or no reader: a UART drops what nobody reads
            written = 0
        self.tx_dropped_bytes += len(data) - written
