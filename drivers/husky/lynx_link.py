"""The CAN side of the Husky A300: one python-can bus to four Lynx motor controllers.

:class:`LynxLink` owns the bus (``can.Bus(interface=..., channel=...)``; ``socketcan``/``vcan0``
on the robot, where the MCU bridges the physical bus over UDP, spec §9.2; ``virtual`` in tests),
kept open by a :class:`drivers.link.ReconnectingReader` (a lost interface is reopened every
``reconnect_backoff_s``); the per-node state each controller last reported
(:class:`WheelState`); odometry integrated from the wheels' velocity feedback; and the
system-protection broadcast, the host's heartbeat to the nodes. Commands and the safety
decisions are the facade's (:mod:`drivers.husky.a300`); python-can exceptions become
:class:`~drivers.errors.TransportError` here and nowhere else.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import can
import structlog

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.errors import DeviceUnavailableError, ProtocolError, TransportError
from drivers.geometry import Pose2D
from drivers.husky import kinematics as kin
from drivers.husky.a300_params import A300Params, LynxJoint
from drivers.husky.lynx import (
    Feedback,
    FeedbackIndex,
    FirmwareVersion,
    LynxFrame,
    MotorProtection,
    ProtectionState,
    StatusFlags,
    StatusIndex,
    SystemProtection,
    Temperature,
    VelocityDemand,
    decode,
    encode,
)
from drivers.link import ReconnectingReader
from drivers.types import Odometry

__all__ = ["NEVER", "LynxLink", "WheelListener", "WheelState"]

log = structlog.get_logger(__name__)

NEVER = float("-inf")
#: one blocking receive; bounds how long close() waits for the reader
_RECV_TIMEOUT_S = 0.05


@dataclass(frozen=True, slots=True)
class WheelState:
    """What one Lynx controller last reported; ``None`` = not reported yet.

    ``velocity_radps`` is the wheel's own rotation (forward positive on both sides), after the
    joint direction was taken out.
    """

    joint: LynxJoint
    velocity_radps: float | None = None
    current_a: float | None = None
    voltage_v: float | None = None
    motor_temperature_c: float | None = None
    mcu_temperature_c: float | None = None
    pcb_temperature_c: float | None = None
    status_flags: int | None = None
    warning_flags: int | None = None
    error_flags: int | None = None
    protection: ProtectionState | None = None
    firmware: FirmwareVersion | None = None
    feedback_t_mono_s: float = NEVER
    #: the bus's receive stamp of the velocity (interface time base: only differences count)
    velocity_stamp_s: float = NEVER


_FEEDBACK_FIELDS: dict[int, str] = {FeedbackIndex.CURRENT_A: "current_a", FeedbackIndex.VOLTAGE_V: "voltage_v"}
_STATUS_FIELDS: dict[int, str] = {
    StatusIndex.MOTOR_TEMPERATURE: "motor_temperature_c", StatusIndex.MCU_TEMPERATURE: "mcu_temperature_c",
    StatusIndex.PCB_TEMPERATURE: "pcb_temperature_c", StatusIndex.STATUS_FLAGS: "status_flags",
    StatusIndex.WARNING_FLAGS: "warning_flags", StatusIndex.ERROR_FLAGS: "error_flags",
}

#: called on the reader thread with a wheel's state after a frame changed it
WheelListener = Callable[[WheelState], None]


class LynxLink:
    """The bus and what the nodes report. Opening is synchronous (raises
    :class:`DeviceUnavailableError`); :meth:`start` starts the reader."""

    def __init__(self, interface: str, channel: str, params: A300Params, *, on_wheel: WheelListener,
                 bus_kwargs: Mapping[str, Any] | None = None, clock: Clock = SYSTEM_CLOCK):
        self.interface, self.channel, self.params, self.clock = interface, channel, params, clock
        self._bus_kwargs = dict(bus_kwargs or {})
        self._on_wheel = on_wheel
        self._state_lock = threading.Lock()
        self._wheels = {j.node_id: WheelState(j) for j in params.joints}
        self._pose = Pose2D()
        self._odom_t_s = NEVER
        self._odom_sample_t_s = NEVER  # bus time base: only differences are used
        self._body_mps, self._body_radps = 0.0, 0.0
        self.last_frame_t_s = NEVER
        self.foreign_demand_t_s = NEVER
        self.protocol_errors = 0
        self.bus_errors = 0
        #: (state, when) of the last system-protection broadcast (pump thread)
        self._protection_sent: tuple[ProtectionState, float] | None = None
        self._reader: ReconnectingReader[can.BusABC] = ReconnectingReader(
            open=self._open_bus, read=self._read, close=self._shutdown, backoff=params.backoff,
            name="a300-reader", connection_made=self._reopened, connection_lost=self._lost,
            open_failed=self._reopen_failed)
        self._first_bus: can.BusABC | None = self._open_bus()

    @property
    def label(self) -> str:
        return f"{self.interface}:{self.channel}"

    @property
    def bus(self) -> can.BusABC | None:
        """The open bus, or None while it is lost."""
        return self._reader.handle if self._first_bus is None else self._first_bus

    def start(self) -> None:
        self._reader.start(self._first_bus)
        self._first_bus = None

    def wait(self, timeout_s: float) -> bool:
        """Real-time sleep, cut short (True) by :meth:`close`."""
        return self._reader.wait(timeout_s)

    def close(self) -> None:
        self._reader.stop(join_timeout_s=2.0)
        bus, self._first_bus = self._first_bus, None  # never started
        if bus is not None:
            self._shutdown(bus)

    # -- state --------------------------------------------------------------------------------
    def wheels(self) -> tuple[WheelState, ...]:
        """The latest report of each controller, in joint order."""
        with self._state_lock:
            return tuple(self._wheels[j.node_id] for j in self.params.joints)

    def silent_nodes(self) -> list[int]:
        """Nodes without feedback and status flags yet."""
        with self._state_lock:
            return [n for n, w in self._wheels.items() if w.feedback_t_mono_s == NEVER or w.status_flags is None]

    def system_protection(self) -> ProtectionState:
        """The worst protection state any node reported (what the host broadcasts)."""
        with self._state_lock:
            states = [w.protection for w in self._wheels.values() if w.protection is not None]
        return max(states, default=ProtectionState.NORMAL)

    def odometry(self) -> Odometry:
        with self._state_lock:
            return Odometry(self._pose.x_m, self._pose.y_m, self._pose.yaw_rad, self._odom_t_s,
                            self._body_mps, self._body_radps)

    # -- send (pump thread) ---------------------------------------------------------------------
    def send(self, frame: LynxFrame) -> None:
        bus = self.bus
        if bus is None:
            raise TransportError(f"CAN bus {self.label} is not open")
        try:
            bus.send(encode(frame), timeout=0.25 / self.params.command_rate_hz)
        except (can.CanError, OSError) as exc:
            raise TransportError(f"CAN send on {self.label} failed: {exc}") from exc

    @property
    def protection_broadcast(self) -> ProtectionState:
        """The state last broadcast (NORMAL before the first)."""
        last = self._protection_sent
        return ProtectionState.NORMAL if last is None else last[0]

    def broadcast_protection(self, state: ProtectionState, now_s: float) -> None:
        """The host tells every driver the worst protection state of all (LYNX system_protection):
        on change, and every ``protection_period_s``."""
        last = self._protection_sent
        if last is not None and last[0] == state and now_s - last[1] < self.params.protection_period_s:
            return
        self._protection_sent = (state, now_s)
        for joint in self.params.joints:
            self.send(SystemProtection(joint.node_id, state))

    # -- bus (reader thread) ----------------------------------------------------------------------
    def _open_bus(self) -> can.BusABC:
        try:
            return can.Bus(interface=self.interface, channel=self.channel, **self._bus_kwargs)
        except (can.CanError, OSError, ValueError) as exc:
            raise DeviceUnavailableError(f"cannot open CAN bus {self.label}: {exc}") from exc

    def _shutdown(self, bus: can.BusABC) -> None:
        try:
            bus.shutdown()
        except (can.CanError, OSError) as exc:
            log.debug("a300.shutdown_failed", error=str(exc))

    def _reopened(self, bus: can.BusABC) -> None:
        log.info("a300.bus_reopened", channel=self.channel)

    def _reopen_failed(self, exc: BaseException, attempts: int) -> None:
        log.debug("a300.reopen_failed", error=str(exc), attempts=attempts)

    def _lost(self, exc: BaseException) -> None:
        if isinstance(exc, can.CanError | OSError):
            self.bus_errors += 1
            log.warning("a300.bus_lost", channel=self.channel, error=str(exc))
        else:  # a bug: the reader reopens the bus rather than die
            log.error("a300.reader_failed", channel=self.channel, error=str(exc), error_type=type(exc).__name__)

    def _read(self, bus: can.BusABC) -> None:
        message = bus.recv(timeout=_RECV_TIMEOUT_S)
        if message is not None:
            self._handle(message, self.clock.monotonic())

    def _handle(self, message: can.Message, now_s: float) -> None:
        try:
            frame = decode(message)
        except ProtocolError as exc:
            self.protocol_errors += 1
            log.debug("a300.bad_frame", error=str(exc))
            return
        if frame.node_id not in self._wheels:
            return
        if isinstance(frame, VelocityDemand):  # we never receive our own frames
            self.foreign_demand_t_s = now_s
            return
        velocity_sample = isinstance(frame, Feedback) and frame.index == FeedbackIndex.VELOCITY_RADPS
        # odometry runs on the bus's receive stamps: the true sample spacing even when this
        # thread runs late (an interface without stamps: our own clock)
        sample_t_s = message.timestamp or now_s
        with self._state_lock:
            wheel = self._wheels[frame.node_id]
            updated = self._apply(wheel, frame, now_s, sample_t_s)
            if updated is wheel:
                return
            if velocity_sample:
                self._advance_pose(sample_t_s)  # on the speeds that held until this sample
            self._wheels[frame.node_id] = updated
            self.last_frame_t_s = now_s
            if velocity_sample:
                self._update_body_velocity(now_s, sample_t_s)
        self._on_wheel(updated)

    def _apply(self, wheel: WheelState, frame: LynxFrame, now_s: float, sample_t_s: float) -> WheelState:
        """``wheel`` updated by ``frame`` (the same object when the frame changes nothing)."""
        match frame:
            case Feedback(index=index, value=value):
                if not math.isfinite(value):
                    self.protocol_errors += 1
                    return wheel
                if index == FeedbackIndex.VELOCITY_RADPS:
                    sign = wheel.joint.direction if self.params.feedback_sign == "motor" else 1
                    return dataclasses.replace(wheel, velocity_radps=value * sign, velocity_stamp_s=sample_t_s,
                                               feedback_t_mono_s=now_s)
                changes: dict[str, Any] = {"feedback_t_mono_s": now_s}
                if index in _FEEDBACK_FIELDS:
                    changes[_FEEDBACK_FIELDS[index]] = value
                return dataclasses.replace(wheel, **changes)
            case Temperature(sensor=index, temperature_c=reading) | StatusFlags(kind=index, flags=reading):
                status: dict[str, Any] = {_STATUS_FIELDS[index]: reading}
                return dataclasses.replace(wheel, **status)
            case MotorProtection(state=state):
                return dataclasses.replace(wheel, protection=state)
            case FirmwareVersion():
                return dataclasses.replace(wheel, firmware=frame)
        return wheel

    def _side_speeds(self, sample_t_s: float) -> tuple[float, float] | None:
        """``(left_mps, right_mps)``: the mean of each side's fresh wheels, or None if a side
        has none."""
        p = self.params
        side_radps: dict[str, list[float]] = {"left": [], "right": []}
        for wheel in self._wheels.values():
            if wheel.velocity_radps is not None and sample_t_s - wheel.velocity_stamp_s <= p.feedback_timeout_s:
                side_radps[wheel.joint.side].append(wheel.velocity_radps)
        if not side_radps["left"] or not side_radps["right"]:
            return None
        left, right = side_radps["left"], side_radps["right"]
        return sum(left) / len(left) * p.wheel_radius_m, sum(right) / len(right) * p.wheel_radius_m

    def _advance_pose(self, sample_t_s: float) -> None:
        """Integrate from the previous velocity sample to this one (``sample_t_s``, bus time) on
        the speeds held since then: a zero-order hold of the previous samples, so the four
        wheels' frames arriving one after another do not skew the yaw. A gap longer than the
        feedback timeout is not integrated: nobody measured it."""
        speeds = self._side_speeds(sample_t_s)
        dt_s = sample_t_s - self._odom_sample_t_s
        if speeds is not None and 0.0 < dt_s <= self.params.feedback_timeout_s:
            left_mps, right_mps = speeds
            self._pose = kin.integrate_odometry(self._pose, left_mps * dt_s, right_mps * dt_s,
                                                self.params.track_width_m, self.params.skid_multiplier)

    def _update_body_velocity(self, now_s: float, sample_t_s: float) -> None:
        """After a sample: the body velocity, and the odometry time when both sides are fresh
        (otherwise the time stays old, so consumers see the odometry go stale)."""
        speeds = self._side_speeds(sample_t_s)
        if speeds is None:
            return
        self._body_mps, self._body_radps = kin.wheels_to_body(*speeds, self.params.track_width_m,
                                                              self.params.skid_multiplier)
        self._odom_t_s, self._odom_sample_t_s = now_s, sample_t_s
