"""Fake Clearpath Lynx motor controllers (one per node, default 101–104) on a python-can bus.

They stand in for the A300's motor drivers at the wire level, using the same codec
(:mod:`drivers.husky.lynx`) as the driver: ``with FakeLynx("test-bus") as lynx:`` then open
``A300Base("virtual", "test-bus")`` (``interface="socketcan", channel="vcan0"`` works too).

Behaviour (spec §10 "A300"; rates are the host node's configuration, the firmware's own are
UNCONFIRMED):

- VELOCITY_DEMAND sets the node's demand (rad/s, motor sense: the host already applied the
  joint direction). The node's own watchdog zeroes the demand ``watchdog_s`` after the last one
  (the real timeout is UNCONFIRMED).
- FEEDBACK indices 0 (current), 1 (voltage), 2 (velocity, motor sense) at ``feedback_hz``;
  STATUS flags (status, warning, error) and PROTECTION_MOTOR_STATE at ``status_hz``;
  temperatures and firmware version every ``slow_every``-th status cycle.
- Status flags: ADC calibrated (bit 0), rotor calibrated (bit 1), first velocity received
  (bit 4) and e-stopped (``estop_flag_bit``, 5 as in the newer LynxStatus.msg).
- The wheels stop (effective demand 0) during an e-stop, while this node's protection state or
  the system protection state the host broadcasts is OVERHEATED or ERROR, and while error flags
  are set. Demands are not buffered: after the e-stop the newest demand applies (DOC-A300).

Fault switches: :meth:`set_silent` (a node, or all, neither sends nor listens and its wheel is
not driven, as if unpowered),
:meth:`set_estop`, :meth:`set_protection`, :meth:`set_error_flags`, :meth:`set_warning_flags`,
:meth:`set_drop_probability` (each frame in either direction lost at random, seeded).

Pluggable motion: ``motion`` is any :class:`LynxMotion`. Once per feedback cycle the fake calls
``motion.step({node_id: effective_demand_radps}, dt_s)`` and reports the velocities it returns
(motor sense; wheel sense = motor sense × the joint direction, spec §9.4: +1 for 101/102, −1
for 103/104). The default :class:`SlewMotion` slews each wheel toward its demand at a fixed
angular acceleration; the simulated world passes :class:`drivers.sim.can_devices.SimLynxMotion`,
which applies the demands to the simulated robot and returns its *wheel* speeds: zero for a
robot blocked by an obstacle, the commanded speed with ``sim.wheel_slip`` (the body stays put).
Times come from ``clock`` (the world's clock in
simulation); bus waits are real time, capped at a few milliseconds.
"""

from __future__ import annotations

import random
import threading
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, Self

import can
import structlog

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.errors import ProtocolError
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

__all__ = ["DEFAULT_NODE_IDS", "FakeLynx", "LynxMotion", "SlewMotion"]

log = structlog.get_logger(__name__)

DEFAULT_NODE_IDS = (101, 102, 103, 104)
_NEVER = float("-inf")


class LynxMotion(Protocol):
    """The plant behind the fake controllers (see the module docstring)."""

    def step(self, demands_radps: Mapping[int, float], dt_s: float) -> Mapping[int, float]:
        """Apply each node's effective demand for ``dt_s``; return each node's velocity."""
        ...


class SlewMotion:
    """Each wheel slews toward its demand at ``accel_radps2`` (about 4 m/s² at r = 0.1625 m)."""

    def __init__(self, accel_radps2: float = 25.0):
        if accel_radps2 <= 0:
            raise ValueError(f"accel_radps2 must be > 0, got {accel_radps2}")
        self.accel_radps2 = accel_radps2
        self._velocity: dict[int, float] = {}

    def step(self, demands_radps: Mapping[int, float], dt_s: float) -> Mapping[int, float]:
        max_step = self.accel_radps2 * dt_s
        for node_id, demand in demands_radps.items():
            current = self._velocity.get(node_id, 0.0)
            self._velocity[node_id] = current + max(-max_step, min(max_step, demand - current))
        return dict(self._velocity)


@dataclass
class _Node:
    """One fake controller's state (guarded by FakeLynx._lock)."""

    node_id: int
    demand_radps: float = 0.0
    demand_t_s: float = _NEVER
    velocity_radps: float = 0.0
    travel_rad: float = 0.0
    first_velocity: bool = False
    protection: ProtectionState = ProtectionState.NORMAL
    warning_flags: int = 0
    error_flags: int = 0
    motor_temperature_c: float = 30.0
    silent: bool = False
    demands_received: int = 0


class FakeLynx:
    """Four (by default) fake Lynx controllers sharing one bus connection and one thread."""

    def __init__(self, channel: str, *, interface: str = "virtual",
                 node_ids: Iterable[int] = DEFAULT_NODE_IDS, feedback_hz: float = 50.0,
                 status_hz: float = 20.0, slow_every: int = 10, watchdog_s: float = 0.25,
                 motion: LynxMotion | None = None, clock: Clock = SYSTEM_CLOCK,
                 firmware: tuple[int, int, int] = (1, 0, 1), voltage_v: float = 25.2,
                 estop_flag_bit: int = 5, seed: int = 0):
        if feedback_hz <= 0 or status_hz <= 0 or watchdog_s <= 0 or slow_every < 1:
            raise ValueError("feedback_hz, status_hz, watchdog_s and slow_every must be positive")
        self.channel = channel
        self.feedback_period_s = 1.0 / feedback_hz
        self.status_period_s = 1.0 / status_hz
        self.slow_every = slow_every
        self.watchdog_s = watchdog_s
        self.motion: LynxMotion = motion or SlewMotion()
        self.clock = clock
        self.firmware = firmware
        self.voltage_v = voltage_v
        self.estop_flag_bit = estop_flag_bit
        self._nodes = {n: _Node(n) for n in node_ids}
        self._lock = threading.Lock()
        self._random = random.Random(seed)
        self._drop_probability = 0.0
        self._estop = False
        self._system_protection = ProtectionState.NORMAL
        #: (t_mono_s, node_id, velocity_radps) of every demand received, newest last
        self.demand_log: deque[tuple[float, int, float]] = deque(maxlen=20_000)
        #: (t_mono_s, node_id, state) of every system-protection frame received
        self.protection_log: deque[tuple[float, int, ProtectionState]] = deque(maxlen=2_000)
        self.frames_sent = 0
        self.frames_dropped = 0
        self.protocol_errors = 0
        # frames carry the fake's clock as their stamp (virtual keeps it; a real interface
        # stamps in the kernel), so receivers see the true sample spacing
        self._bus = can.Bus(interface=interface, channel=channel, preserve_timestamps=True)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fake-lynx", daemon=True)
        self._started = False

    # -- lifecycle ----------------------------------------------------------------------------
    def start(self) -> Self:
        if not self._started:
            self._started = True
            self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._bus.shutdown()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # -- fault switches -----------------------------------------------------------------------
    def set_silent(self, silent: bool = True, node_ids: Iterable[int] | None = None) -> None:
        """Nodes (default all) stop sending and listening, as if unpowered."""
        with self._lock:
            for node in self._select(node_ids):
                node.silent = silent

    def set_estop(self, on: bool = True) -> None:
        with self._lock:
            self._estop = on

    def set_protection(self, node_id: int, state: ProtectionState) -> None:
        with self._lock:
            self._nodes[node_id].protection = ProtectionState(state)

    def set_error_flags(self, node_id: int, flags: int) -> None:
        with self._lock:
            self._nodes[node_id].error_flags = flags

    def set_warning_flags(self, node_id: int, flags: int) -> None:
        with self._lock:
            self._nodes[node_id].warning_flags = flags

    def set_temperature(self, node_id: int, motor_c: float) -> None:
        with self._lock:
            self._nodes[node_id].motor_temperature_c = motor_c

    def set_drop_probability(self, probability: float) -> None:
        if not 0.0 <= probability <= 1.0:
            raise ValueError(f"probability must be in [0, 1], got {probability}")
        with self._lock:
            self._drop_probability = probability

    # -- observation --------------------------------------------------------------------------
    def demand(self, node_id: int) -> float:
        """The newest demand this node accepted (motor sense, rad/s; 0 after its watchdog)."""
        with self._lock:
            node = self._nodes[node_id]
            return node.demand_radps if self._demand_alive(node, self.clock.monotonic()) else 0.0

    def velocity(self, node_id: int) -> float:
        """The node's wheel velocity (motor sense, rad/s) as it last reported it."""
        with self._lock:
            return self._nodes[node_id].velocity_radps

    def travel_rad(self, node_id: int) -> float:
        """Rotation integrated from the reported velocities (motor sense): the ground truth
        a test compares odometry with."""
        with self._lock:
            return self._nodes[node_id].travel_rad

    def demands_received(self, node_id: int) -> int:
        with self._lock:
            return self._nodes[node_id].demands_received

    @property
    def system_protection(self) -> ProtectionState:
        with self._lock:
            return self._system_protection

    # -- the controllers' loop ----------------------------------------------------------------
    def _select(self, node_ids: Iterable[int] | None) -> list[_Node]:
        return list(self._nodes.values()) if node_ids is None else [self._nodes[n] for n in node_ids]

    def _demand_alive(self, node: _Node, now_s: float) -> bool:
        return now_s - node.demand_t_s <= self.watchdog_s

    def _run(self) -> None:
        now_s = self.clock.monotonic()
        next_feedback_s = now_s
        next_status_s = now_s
        last_step_s = now_s
        status_cycle = 0
        while not self._stop.is_set():
            wait_s = min(next_feedback_s, next_status_s) - self.clock.monotonic()
            try:
                message = self._bus.recv(timeout=min(max(wait_s, 0.0), 0.005))
            except can.CanError as exc:  # our own bus closed under us: stop quietly
                log.debug("fake_lynx.bus_error", error=str(exc))
                return
            if message is not None:
                self._receive(message, self.clock.monotonic())
            now_s = self.clock.monotonic()
            if now_s >= next_feedback_s:
                self._step(now_s - last_step_s, now_s)
                last_step_s = now_s
                self._send_feedback()
                next_feedback_s = max(next_feedback_s + self.feedback_period_s, now_s)
            if now_s >= next_status_s:
                self._send_status(slow=status_cycle % self.slow_every == 0)
                status_cycle += 1
                next_status_s = max(next_status_s + self.status_period_s, now_s)

    def _receive(self, message: can.Message, now_s: float) -> None:
        try:
            frame = decode(message)
        except ProtocolError:
            self.protocol_errors += 1
            return
        with self._lock:
            node = self._nodes.get(frame.node_id)
            if node is None or node.silent or self._random.random() < self._drop_probability:
                return
            if isinstance(frame, VelocityDemand):
                node.demand_radps, node.demand_t_s = frame.velocity_radps, now_s
                node.demands_received += 1
                node.first_velocity = True
                self.demand_log.append((now_s, node.node_id, frame.velocity_radps))
            elif isinstance(frame, SystemProtection):
                self._system_protection = frame.state
                self.protection_log.append((now_s, node.node_id, frame.state))

    def _stopped(self, node: _Node) -> bool:
        return (self._estop or node.error_flags != 0
                or max(node.protection, self._system_protection) >= ProtectionState.OVERHEATED)

    def _step(self, dt_s: float, now_s: float) -> None:
        with self._lock:
            # a silent node is unpowered: its wheel is not driven (and it reports nothing)
            demands = {n.node_id: 0.0 if (n.silent or self._stopped(n) or not self._demand_alive(n, now_s))
                       else n.demand_radps for n in self._nodes.values()}
        velocities = self.motion.step(demands, max(dt_s, 0.0)) if demands else {}
        with self._lock:
            for node_id, velocity in velocities.items():
                node = self._nodes.get(node_id)
                if node is not None:
                    node.travel_rad += (node.velocity_radps + float(velocity)) / 2.0 * max(dt_s, 0.0)
                    node.velocity_radps = float(velocity)

    def _send_feedback(self) -> None:
        with self._lock:
            frames: list[LynxFrame] = []
            for n in self._nodes.values():
                if n.silent:
                    continue
                current_a = 0.3 + 0.15 * abs(n.velocity_radps)
                frames += [Feedback(n.node_id, FeedbackIndex.CURRENT_A, current_a),
                           Feedback(n.node_id, FeedbackIndex.VOLTAGE_V, self.voltage_v),
                           Feedback(n.node_id, FeedbackIndex.VELOCITY_RADPS, n.velocity_radps)]
        self._send_all(frames)

    def _send_status(self, *, slow: bool) -> None:
        with self._lock:
            frames: list[LynxFrame] = []
            for n in self._nodes.values():
                if n.silent:
                    continue
                flags = 0b11 | (n.first_velocity << 4) | (self._estop << self.estop_flag_bit)
                frames += [StatusFlags(n.node_id, StatusIndex.STATUS_FLAGS, flags),
                           StatusFlags(n.node_id, StatusIndex.WARNING_FLAGS, n.warning_flags),
                           StatusFlags(n.node_id, StatusIndex.ERROR_FLAGS, n.error_flags),
                           MotorProtection(n.node_id, n.protection)]
                if slow:
                    frames += [FirmwareVersion(n.node_id, *self.firmware),
                               Temperature(n.node_id, StatusIndex.MOTOR_TEMPERATURE, n.motor_temperature_c),
                               Temperature(n.node_id, StatusIndex.MCU_TEMPERATURE, 35.0),
                               Temperature(n.node_id, StatusIndex.PCB_TEMPERATURE, 32.0)]
        self._send_all(frames)

    def _send_all(self, frames: list[LynxFrame]) -> None:
        for frame in frames:
            with self._lock:
                dropped = self._random.random() < self._drop_probability
            if dropped:
                self.frames_dropped += 1
                continue
            message = encode(frame)
            message.timestamp = self.clock.monotonic()
            try:
                self._bus.send(message)
            except can.CanError as exc:
                log.debug("fake_lynx.send_failed", error=str(exc))
                return
            self.frames_sent += 1
