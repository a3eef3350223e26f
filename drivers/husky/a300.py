"""Husky A300 base: four Clearpath Lynx motor controllers on CAN (spec §9), as a
:class:`drivers.contracts.Base`.

Layers: :mod:`drivers.husky.lynx` is the pure codec; :mod:`drivers.husky.lynx_link` the CAN
side (the python-can bus, kept open by a reconnecting reader; what each node last reported;
odometry from the wheels' velocity feedback; the system-protection broadcast);
:mod:`drivers.husky.a300_params` the geometry, limits and command arithmetic;
:class:`A300Base` here is the facade: the Base contract, the command pump and the safety decisions.

Threads: a :class:`~drivers.contracts.CommandPump` sends one VELOCITY_DEMAND per wheel every
cycle (spec: about 50 Hz; zero once the command is older than ``cmd_timeout_s``) plus the
system-protection broadcast (1 Hz and on change); the link's reader thread decodes feedback,
status and protection frames, integrates odometry and re-opens the bus if the interface goes away.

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

import math
from collections.abc import Mapping
from typing import Any

import structlog

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.contracts import DEFAULT_CMD_TIMEOUT_S, Base, CommandPump
from drivers.errors import DeviceUnavailableError, TransportError
from drivers.husky import kinematics as kin
from drivers.husky.a300_params import (
    A300_JOINTS,
    A300Params,
    LynxJoint,
    cap_sides,
    command_sides,
    limit_rise,
    wheel_demands,
)
from drivers.husky.lynx import ProtectionState, protection_speed_cap_radps
from drivers.husky.lynx_link import NEVER, LynxLink, WheelState
from drivers.types import ZERO_COMMAND, BaseStatus, Odometry, VelocityCommand

__all__ = ["A300_JOINTS", "A300Base", "A300Params", "LynxJoint", "WheelState", "cap_sides", "command_sides",
           "wheel_demands"]

log = structlog.get_logger(__name__)


class A300Base(Base):
    """Husky A300 over CAN. ``A300Base("socketcan", "vcan0")``; tests use ``"virtual"``.

    :param bitrate: passed to ``can.Bus`` (adapters that set it; socketcan ignores it).
    :param bus_kwargs: extra ``can.Bus`` arguments.
    :raises DeviceUnavailableError: the bus cannot be opened, or not every node sent feedback
        within ``params.connect_timeout_s``.
    """

    def __init__(self, interface: str = "socketcan", channel: str = "vcan0", *,
                 params: A300Params | None = None, bitrate: int | None = None,
                 bus_kwargs: Mapping[str, Any] | None = None, cmd_timeout_s: float = DEFAULT_CMD_TIMEOUT_S,
                 clock: Clock = SYSTEM_CLOCK):
        super().__init__(cmd_timeout_s=cmd_timeout_s, clock=clock)
        self.params = params or A300Params()
        self.interface, self.channel = interface, channel
        # pump-thread state
        self._sent = kin.WheelSpeeds(0.0, 0.0)
        self._sent_t_s = NEVER
        bus_options = dict(bus_kwargs or {}) | ({} if bitrate is None else {"bitrate": bitrate})
        self.link = LynxLink(interface, channel, self.params, on_wheel=self._on_wheel, bus_kwargs=bus_options,
                             clock=clock)
        self._pump = CommandPump(self, self._write_command, rate_hz=self.params.command_rate_hz,
                                 name="a300-pump")
        self.link.start()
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
            if not self.link.silent_nodes():
                break
            self.link.wait(0.01)
        missing = self.link.silent_nodes()
        if missing:
            self.close()
            raise DeviceUnavailableError(
                f"CAN bus {self.interface}:{self.channel}: no feedback and status from Lynx node(s) "
                f"{', '.join(map(str, missing))} within {timeout_s:.1f} s")
        # the reader latches too, but may not have got there yet: latched when we return
        for wheel in self.wheels():
            self._on_wheel(wheel)

    # -- Base contract ------------------------------------------------------------------------
    def odometry(self) -> Odometry:
        return self.link.odometry()

    def info(self) -> dict[str, object]:
        data: dict[str, object] = {"backend": "a300", "interface": self.interface, "channel": self.channel}
        for wheel in self.wheels():
            fw = wheel.firmware
            version = "" if fw is None else f" firmware {fw.major}.{fw.minor}.{fw.patch}" + " debug" * fw.debug_build
            data[f"lynx_{wheel.joint.node_id}"] = wheel.joint.name + version
        return data

    def system_protection(self) -> ProtectionState:
        """The worst protection state any node reported (what the host broadcasts)."""
        return self.link.system_protection()

    @property
    def speed_cap_radps(self) -> float | None:
        """The per-wheel demand cap in force now (rad/s), or None when uncapped."""
        return protection_speed_cap_radps(self.system_protection())

    def wheels(self) -> tuple[WheelState, ...]:
        """The latest report of each controller, in joint order."""
        return self.link.wheels()

    @property
    def bus_errors(self) -> int:
        return self.link.bus_errors

    @property
    def protocol_errors(self) -> int:
        return self.link.protocol_errors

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
        if now_s - self.link.foreign_demand_t_s <= 1.0:
            faults.append("another host is sending velocity demands to these nodes")
        bus_open = self.link.bus is not None
        if not bus_open:
            faults.append(f"CAN bus {self.interface}:{self.channel} not open")
        if self.estop_reason is not None:
            faults.append(f"e-stop latched: {self.estop_reason}")
        return BaseStatus(
            connected=bus_open and len(fresh) == len(wheels),
            estop=any(self._estopped(w) for w in fresh),
            estop_latched=self.estop_latched,
            # the base limits its output: THROTTLED (or worse) caps the wheel demands
            current_limit=cap_radps is not None,
            battery_v=sum(volts) / len(volts) if volts else None,
            temperatures_c=temperatures_c,
            faults=tuple(faults),
            t_mono_s=self.link.last_frame_t_s,
        )

    def _on_command(self, command: VelocityCommand) -> None:
        if self.params.kick_on_command:
            self._pump.kick()  # send at once instead of at the next cycle

    def _close(self) -> None:
        try:
            self._pump.stop(final=ZERO_COMMAND)
        except TransportError as exc:
            log.warning("a300.final_zero_failed", error=str(exc))
        self.link.close()
        log.info("a300.closed", channel=self.channel)

    # -- safety (the link's reader thread) ----------------------------------------------------
    def _on_wheel(self, wheel: WheelState) -> None:
        reason = self._stop_reason(wheel)
        if reason is not None and not self.estop_latched:
            self._latch_estop(reason)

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
            faults.append(f"{tag}: no feedback" if wheel.feedback_t_mono_s == NEVER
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

    # -- command pump (its own thread) --------------------------------------------------------
    def _write_command(self, command: VelocityCommand) -> None:
        p = self.params
        now_s = self.clock.monotonic()
        # one snapshot per cycle: the state broadcast is the state the demands are capped by
        state = self.system_protection()
        cap_radps = protection_speed_cap_radps(state)
        if state != self.link.protection_broadcast:  # the last broadcast is the cap in force until now
            log.warning("a300.speed_cap", protection=state.name, max_wheel_radps=cap_radps)
        target = cap_sides(command_sides(command, p), cap_radps, p)
        dt_s = min(max(now_s - self._sent_t_s, 0.0), 2.0 / p.command_rate_hz)
        step = p.max_accel_mps2 * dt_s
        # the ramp never overshoots its target, so the capped target bounds what is sent
        sides = kin.WheelSpeeds(limit_rise(self._sent.left_mps, target.left_mps, step),
                                limit_rise(self._sent.right_mps, target.right_mps, step))
        self._sent, self._sent_t_s = sides, now_s
        self.link.broadcast_protection(state, now_s)
        for demand in wheel_demands(sides, p, cap_radps):
            self.link.send(demand)
