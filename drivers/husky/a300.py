"""Husky A300 base: four Clearpath Lynx motor controllers on CAN (spec §9), as a
:class:`drivers.contracts.Base`.

Layers: :mod:`drivers.husky.lynx` is the pure codec; the transport is a python-can
``can.Bus(interface=..., channel=...)`` (``socketcan``/``vcan0`` on the robot, where the MCU
bridges the physical bus over UDP, spec §9.2; ``virtual`` in tests; any python-can interface by
config); :class:`A300Base` is the facade.

Threads: a :class:`~drivers.contracts.CommandPump` sends one VELOCITY_DEMAND per wheel every
cycle (spec: about 50 Hz; zero once the command is older than ``cmd_timeout_s``) plus the
system-protection broadcast (1 Hz and on change); a reader thread decodes feedback, status and
protection frames, integrates odometry from the wheels' velocity feedback and re-opens the bus
if the interface goes away.

Decisions on UNCONFIRMED points (docs/husky-base.md, "A300"): FEEDBACK velocity is taken in the
motor's sense, like the demand (``feedback_sign="motor"``); the e-stop is status-flag bit 5
(newer LynxStatus.msg; ``estop_flag_bit``); an e-stop flag, a protection state of OVERHEATED or
ERROR, or non-zero error flags latch the base's e-stop; a node silent for ``feedback_timeout_s``
makes the base read as disconnected and odometry as stale.

Protection (as Clearpath's Lynx hardware interface does it, LYNX-HW): the system protection
state is the worst state any node reports; while it is THROTTLED every wheel demand is capped
at 6.1535 rad/s, while OVERHEATED (or ERROR) at 1.2307 rad/s
(:data:`~drivers.husky.lynx.PROTECTION_SPEED_CAP_RADPS`). Both sides are scaled together, so a
turn keeps its curvature. Each pump cycle takes one snapshot of the state, broadcasts it (on
change and at 1 Hz) *before* that cycle's demands, and caps the demands by it: on the wire,
every demand after a THROTTLED broadcast is within the cap.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import can
import structlog

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.contracts import DEFAULT_CMD_TIMEOUT_S, Base, CommandPump
from drivers.errors import DeviceUnavailableError, ProtocolError, TransportError
from drivers.husky import kinematics as kin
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
    protection_speed_cap_radps,
)
from drivers.types import ZERO_COMMAND, BaseStatus, Odometry, VelocityCommand

__all__ = ["A300_JOINTS", "A300Base", "A300Params", "LynxJoint", "WheelState", "cap_sides", "command_sides",
           "wheel_demands"]

log = structlog.get_logger(__name__)

_NEVER = float("-inf")


@dataclass(frozen=True, slots=True)
class LynxJoint:
    """One wheel: its CAN node and the sign applied to its demand (spec §9.4)."""

    name: str
    node_id: int
    direction: Literal[1, -1]
    side: Literal["left", "right"]

    @property
    def label(self) -> str:
        return f"lynx {self.node_id} ({self.name})"


A300_JOINTS: tuple[LynxJoint, ...] = (
    LynxJoint("rear_left_wheel_joint", 101, 1, "left"),
    LynxJoint("front_left_wheel_joint", 102, 1, "left"),
    LynxJoint("front_right_wheel_joint", 103, -1, "right"),
    LynxJoint("rear_right_wheel_joint", 104, -1, "right"),
)


@dataclass(frozen=True, slots=True)
class A300Params:
    """Geometry, limits and timing. Defaults are spec §9.4 (A300-CTL)."""

    wheel_radius_m: float = 0.1625
    track_width_m: float = 0.562
    skid_multiplier: float = 1.75
    max_linear_mps: float = 2.0
    max_angular_radps: float = 2.0
    max_accel_mps2: float = 4.0
    command_rate_hz: float = 50.0
    feedback_timeout_s: float = 0.5
    protection_period_s: float = 1.0
    deadband_radps: float = 0.01
    estop_flag_bit: int = 5
    feedback_sign: Literal["motor", "wheel"] = "motor"
    reconnect_backoff_s: float = 0.5
    #: the constructor waits this long for feedback and status flags from every node (0: do not wait)
    connect_timeout_s: float = 2.0
    #: send a new command at once instead of at the next pump cycle
    kick_on_command: bool = True
    joints: tuple[LynxJoint, ...] = A300_JOINTS

    def __post_init__(self) -> None:
        for name in ("wheel_radius_m", "track_width_m", "skid_multiplier", "max_linear_mps",
                     "max_angular_radps", "max_accel_mps2", "feedback_timeout_s",
                     "protection_period_s", "reconnect_backoff_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.connect_timeout_s < 0:
            raise ValueError(f"connect_timeout_s must be >= 0, got {self.connect_timeout_s}")
        if not 0 <= self.estop_flag_bit <= 31:
            raise ValueError(f"estop_flag_bit must be 0..31, got {self.estop_flag_bit}")
        if len({j.node_id for j in self.joints}) != len(self.joints) or not self.joints:
            raise ValueError("joints must have distinct node ids")
        if {j.side for j in self.joints} != {"left", "right"}:
            raise ValueError("joints must include both sides")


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
    feedback_t_mono_s: float = _NEVER
    #: the bus's receive stamp of the velocity (interface time base: only differences count)
    velocity_stamp_s: float = _NEVER


_FEEDBACK_FIELDS: dict[int, str] = {FeedbackIndex.CURRENT_A: "current_a", FeedbackIndex.VOLTAGE_V: "voltage_v"}
_STATUS_FIELDS: dict[int, str] = {
    StatusIndex.MOTOR_TEMPERATURE: "motor_temperature_c", StatusIndex.MCU_TEMPERATURE: "mcu_temperature_c",
    StatusIndex.PCB_TEMPERATURE: "pcb_temperature_c", StatusIndex.STATUS_FLAGS: "status_flags",
    StatusIndex.WARNING_FLAGS: "warning_flags", StatusIndex.ERROR_FLAGS: "error_flags",
}


def _limit_rise(current: float, target: float, max_step: float) -> float:
    """Acceleration-limit speeding up only: slowing down and stopping take effect at once."""
    if target == 0.0 or (current * target > 0.0 and abs(target) <= abs(current)):
        return target
    start = current if current * target > 0.0 else 0.0
    return kin.slew_toward(start, target, max_step)


def command_sides(command: VelocityCommand, params: A300Params) -> kin.WheelSpeeds:
    """Side ground speeds for a body command: clamped per component, then both sides scaled
    together so neither exceeds ``max_linear_mps`` (the turn keeps its curvature)."""
    linear, angular = kin.clamp_body(command.linear_mps, command.angular_radps,
                                     params.max_linear_mps, params.max_angular_radps)
    sides = kin.body_to_wheels(linear, angular, params.track_width_m, params.skid_multiplier)
    return kin.saturate_wheels(sides, params.max_linear_mps)


def cap_sides(sides: kin.WheelSpeeds, max_wheel_radps: float | None, params: A300Params) -> kin.WheelSpeeds:
    """``sides`` scaled together so that no wheel turns faster than ``max_wheel_radps`` (the
    protection cap; None: unchanged). One factor for both sides keeps the turn's curvature,
    as Clearpath's hardware interface scales all joints by ``max / highest``."""
    if max_wheel_radps is None:
        return sides
    highest_radps = max(abs(sides.left_mps), abs(sides.right_mps)) / params.wheel_radius_m
    if highest_radps <= max_wheel_radps:
        return sides
    scale = max_wheel_radps / highest_radps
    return kin.WheelSpeeds(sides.left_mps * scale, sides.right_mps * scale)


def wheel_demands(sides: kin.WheelSpeeds, params: A300Params,
                  max_wheel_radps: float | None = None) -> tuple[VelocityDemand, ...]:
    """One VELOCITY_DEMAND per joint: side speed / radius (0 below the deadband, as the
    Clearpath hardware interface does), times the joint's direction (spec §9.4).
    ``max_wheel_radps`` clamps each demand (after :func:`cap_sides` this only removes the last
    bit of float rounding, so the value on the wire never exceeds the cap)."""
    demands = []
    for joint in params.joints:
        wheel_radps = (sides.left_mps if joint.side == "left" else sides.right_mps) / params.wheel_radius_m
        if abs(wheel_radps) < params.deadband_radps:
            wheel_radps = 0.0
        if max_wheel_radps is not None:
            wheel_radps = max(-max_wheel_radps, min(max_wheel_radps, wheel_radps))
        # +0.0, never -0.0, on the wire for a stopped right wheel
        demands.append(VelocityDemand(joint.node_id, wheel_radps * joint.direction if wheel_radps else 0.0))
    return tuple(demands)


class A300Base(Base):
    """Husky A300 over CAN. ``A300Base("socketcan", "vcan0")``; tests use ``"virtual"``.

    :param bus_kwargs: extra ``can.Bus`` arguments (``bitrate`` for adapters that need it).
    :raises DeviceUnavailableError: the bus cannot be opened, or not every node sent feedback
        within ``params.connect_timeout_s``.
    """

    def __init__(self, interface: str = "socketcan", channel: str = "vcan0", *,
                 params: A300Params | None = None, bus_kwargs: Mapping[str, Any] | None = None,
                 cmd_timeout_s: float = DEFAULT_CMD_TIMEOUT_S, clock: Clock = SYSTEM_CLOCK):
        super().__init__(cmd_timeout_s=cmd_timeout_s, clock=clock)
        self.params = params or A300Params()
        self.interface, self.channel = interface, channel
        self._bus_kwargs = dict(bus_kwargs or {})
        self._state_lock = threading.Lock()
        self._wheels = {j.node_id: WheelState(j) for j in self.params.joints}
        self._pose = kin.Pose2D()
        self._odom_t_s = _NEVER
        self._odom_sample_t_s = _NEVER  # bus time base: only differences are used
        self._body_mps, self._body_radps = 0.0, 0.0
        self._last_frame_t_s = _NEVER
        self._foreign_demand_t_s = _NEVER
        self.protocol_errors = 0
        self.bus_errors = 0
        # pump-thread state
        self._sent = kin.WheelSpeeds(0.0, 0.0)
        self._sent_t_s = _NEVER
        self._protection_sent: tuple[ProtectionState, float] | None = None
        self._cap_state = ProtectionState.NORMAL
        self._bus: can.BusABC | None = self._open_bus()
        self._stop_reader = threading.Event()
        self._pump = CommandPump(self, self._write_command, rate_hz=self.params.command_rate_hz,
                                 name="a300-pump")
        self._reader = threading.Thread(target=self._read_loop, name="a300-reader", daemon=True)
        self._reader.start()
        self._pump.start()
        self._wait_for_nodes()
        log.info("a300.opened", interface=interface, channel=channel,
                 nodes=[j.node_id for j in self.params.joints])

    def _wait_for_nodes(self) -> None:
        timeout_s = self.params.connect_timeout_s
        if timeout_s == 0:
            return
        # counted in real waits, so a scripted clock that stands still cannot hang us here
        for _ in range(math.ceil(timeout_s / 0.01)):
            if not self._silent_nodes():
                break
            self._stop_reader.wait(0.01)
        missing = self._silent_nodes()
        if missing:
            self.close()
            raise DeviceUnavailableError(
                f"CAN bus {self.interface}:{self.channel}: no feedback and status from Lynx node(s) "
                f"{', '.join(map(str, missing))} within {timeout_s:.1f} s")
        # the reader latches too, but may not have got there yet: latched when we return
        for wheel in self.wheels():
            reason = self._stop_reason(wheel)
            if reason is not None and not self.estop_latched:
                self._latch_estop(reason)

    def _silent_nodes(self) -> list[int]:
        with self._state_lock:
            # status flags too, so an e-stop already present latches before the first command
            return [n for n, w in self._wheels.items() if w.feedback_t_mono_s == _NEVER or w.status_flags is None]

    # -- Base contract ------------------------------------------------------------------------
    def odometry(self) -> Odometry:
        with self._state_lock:
            return Odometry(self._pose.x_m, self._pose.y_m, self._pose.yaw_rad, self._odom_t_s,
                            self._body_mps, self._body_radps)

    def info(self) -> dict[str, object]:
        data: dict[str, object] = {"backend": "a300", "interface": self.interface, "channel": self.channel}
        for wheel in self.wheels():
            fw = wheel.firmware
            version = "" if fw is None else f" firmware {fw.major}.{fw.minor}.{fw.patch}" + " debug" * fw.debug_build
            data[f"lynx_{wheel.joint.node_id}"] = wheel.joint.name + version
        return data

    def system_protection(self) -> ProtectionState:
        """The worst protection state any node reported (what the host broadcasts)."""
        with self._state_lock:
            states = [w.protection for w in self._wheels.values() if w.protection is not None]
        return max(states, default=ProtectionState.NORMAL)

    @property
    def speed_cap_radps(self) -> float | None:
        """The per-wheel demand cap in force now (rad/s), or None when uncapped."""
        return protection_speed_cap_radps(self.system_protection())

    def wheels(self) -> tuple[WheelState, ...]:
        """The latest report of each controller, in joint order."""
        with self._state_lock:
            return tuple(self._wheels[j.node_id] for j in self.params.joints)

    def status(self) -> BaseStatus:
        now_s = self.clock.monotonic()
        wheels = self.wheels()
        fresh = [w for w in wheels if now_s - w.feedback_t_mono_s <= self.params.feedback_timeout_s]
        volts = [w.voltage_v for w in fresh if w.voltage_v is not None]
        temps = [getattr(w, name) for name in ("motor_temperature_c", "mcu_temperature_c", "pcb_temperature_c")
                 for w in wheels]
        # a fixed order or nothing: positions must mean the same sensor every time (no NaNs)
        temperatures_c = () if None in temps else tuple(float(t) for t in temps)
        faults = [f for w in wheels for f in self._wheel_faults(w, now_s)]
        system_state = self.system_protection()
        cap_radps = protection_speed_cap_radps(system_state)
        if cap_radps is not None:
            faults.append(f"wheel demands capped at {cap_radps:g} rad/s (system protection {system_state.name})")
        if now_s - self._foreign_demand_t_s <= 1.0:
            faults.append("another host is sending velocity demands to these nodes")
        if self._bus is None:
            faults.append(f"CAN bus {self.interface}:{self.channel} not open")
        if self.estop_reason is not None:
            faults.append(f"e-stop latched: {self.estop_reason}")
        return BaseStatus(
            connected=self._bus is not None and len(fresh) == len(wheels),
            estop=any(self._estopped(w) for w in fresh),
            estop_latched=self.estop_latched,
            # the base limits its output: THROTTLED (or worse) caps the wheel demands
            current_limit=cap_radps is not None,
            battery_v=sum(volts) / len(volts) if volts else None,
            temperatures_c=temperatures_c,
            faults=tuple(faults),
            t_mono_s=self._last_frame_t_s,
        )

    def _on_command(self, command: VelocityCommand) -> None:
        if self.params.kick_on_command:
            self._pump.kick()  # send at once instead of at the next cycle

    def _close(self) -> None:
        try:
            self._pump.stop(final=ZERO_COMMAND)
        except TransportError as exc:
            log.warning("a300.final_zero_failed", error=str(exc))
        self._stop_reader.set()
        self._reader.join(timeout=2.0)
        self._drop_bus()
        log.info("a300.closed", channel=self.channel)

    # -- status helpers -----------------------------------------------------------------------
    def _estopped(self, wheel: WheelState) -> bool:
        return wheel.status_flags is not None and bool(wheel.status_flags >> self.params.estop_flag_bit & 1)

    def _stop_reason(self, wheel: WheelState) -> str | None:
        """Why this wheel's report must stop the robot (latched), if it must."""
        tag = wheel.joint.label
        if self._estopped(wheel):
            return f"{tag}: e-stop"
        if wheel.protection is not None and wheel.protection >= ProtectionState.OVERHEATED:
            return f"{tag}: protection {wheel.protection.name}"
        if wheel.error_flags:
            return f"{tag}: error flags {wheel.error_flags:#010x}"
        return None

    def _wheel_faults(self, wheel: WheelState, now_s: float) -> list[str]:
        tag = wheel.joint.label
        faults = []
        age_s = now_s - wheel.feedback_t_mono_s
        if age_s > self.params.feedback_timeout_s:
            faults.append(f"{tag}: no feedback" if wheel.feedback_t_mono_s == _NEVER
                          else f"{tag}: no feedback for {age_s:.2f} s")
        if wheel.protection is not None and wheel.protection != ProtectionState.NORMAL:
            faults.append(f"{tag}: protection {wheel.protection.name}")
        if wheel.error_flags:
            faults.append(f"{tag}: error flags {wheel.error_flags:#010x}")
        if wheel.warning_flags:
            faults.append(f"{tag}: warning flags {wheel.warning_flags:#010x}")
        if self._estopped(wheel):
            faults.append(f"{tag}: e-stop")
        return faults

    # -- transport ----------------------------------------------------------------------------
    def _open_bus(self) -> can.BusABC:
        try:
            return can.Bus(interface=self.interface, channel=self.channel, **self._bus_kwargs)
        except (can.CanError, OSError, ValueError) as exc:
            raise DeviceUnavailableError(
                f"cannot open CAN bus {self.interface}:{self.channel}: {exc}") from exc

    def _drop_bus(self) -> None:
        bus, self._bus = self._bus, None
        if bus is not None:
            try:
                bus.shutdown()
            except (can.CanError, OSError) as exc:
                log.debug("a300.shutdown_failed", error=str(exc))

    def _send(self, frame: LynxFrame) -> None:
        bus = self._bus
        if bus is None:
            raise TransportError(f"CAN bus {self.interface}:{self.channel} is not open")
        try:
            bus.send(encode(frame), timeout=0.25 / self.params.command_rate_hz)
        except (can.CanError, OSError) as exc:
            raise TransportError(f"CAN send on {self.interface}:{self.channel} failed: {exc}") from exc

    # -- command pump (its own thread) --------------------------------------------------------
    def _write_command(self, command: VelocityCommand) -> None:
        p = self.params
        now_s = self.clock.monotonic()
        # one snapshot per cycle: the state broadcast is the state the demands are capped by
        state = self.system_protection()
        cap_radps = protection_speed_cap_radps(state)
        if state != self._cap_state:
            log.warning("a300.speed_cap", protection=state.name, max_wheel_radps=cap_radps)
            self._cap_state = state
        target = cap_sides(command_sides(command, p), cap_radps, p)
        dt_s = min(max(now_s - self._sent_t_s, 0.0), 2.0 / p.command_rate_hz)
        step = p.max_accel_mps2 * dt_s
        # the ramp never overshoots its target, so the capped target bounds what is sent
        sides = kin.WheelSpeeds(_limit_rise(self._sent.left_mps, target.left_mps, step),
                                _limit_rise(self._sent.right_mps, target.right_mps, step))
        self._sent, self._sent_t_s = sides, now_s
        self._broadcast_protection(state, now_s)
        for demand in wheel_demands(sides, p, cap_radps):
            self._send(demand)

    def _broadcast_protection(self, state: ProtectionState, now_s: float) -> None:
        """The host tells every driver the worst protection state of all (LYNX system_protection)."""
        last = self._protection_sent
        if last is not None and last[0] == state and now_s - last[1] < self.params.protection_period_s:
            return
        self._protection_sent = (state, now_s)
        for joint in self.params.joints:
            self._send(SystemProtection(joint.node_id, state))

    # -- reader (its own thread) --------------------------------------------------------------
    def _read_loop(self) -> None:
        while not self._stop_reader.is_set():
            bus = self._bus
            if bus is None:
                self._reopen()
                continue
            try:
                message = bus.recv(timeout=0.05)
            except (can.CanError, OSError) as exc:
                self.bus_errors += 1
                log.warning("a300.bus_lost", channel=self.channel, error=str(exc))
                self._drop_bus()
                self._stop_reader.wait(self.params.reconnect_backoff_s)
                continue
            if message is not None:
                self._handle(message, self.clock.monotonic())

    def _reopen(self) -> None:
        try:
            self._bus = self._open_bus()
            log.info("a300.bus_reopened", channel=self.channel)
        except DeviceUnavailableError as exc:
            log.debug("a300.reopen_failed", error=str(exc))
            self._stop_reader.wait(self.params.reconnect_backoff_s)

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
            self._foreign_demand_t_s = now_s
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
            self._last_frame_t_s = now_s
            if velocity_sample:
                self._update_body_velocity(now_s, sample_t_s)
        reason = self._stop_reason(updated)
        if reason is not None and not self.estop_latched:
            self._latch_estop(reason)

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
