"""The contact detector on a scripted clock: a unicycle plant with an acceleration limit,
wheel encoders, and a beacon with 2 cm of noise at 16 Hz (the sim's and Marvelmind's ±2 cm)."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from drivers.types import Odometry, VelocityCommand
from huskyloc.config import load_config
from huskyloc.safety import ContactDetector, ContactEvent, ContactParams, PositionSample

LOOP_S = 1.0 / 30.0  # the capture loop runs per camera frame
FIX_S = 1.0 / 16.0
ACCEL_MPS2 = 1.0
ANGULAR_ACCEL_RADPS2 = 3.0


@dataclass
class Plant:
    """``mode``: "free", "blocked" (wheels and body stop), "slip" (wheels follow, body stays)."""

    noise_m: float = 0.02
    seed: int = 0
    mode: str = "free"
    t_s: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0
    odom: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    v_mps: float = 0.0
    w_radps: float = 0.0
    next_fix_s: float = 0.0
    fix: PositionSample | None = None

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)

    def step(self, command: VelocityCommand, dt_s: float) -> None:
        self.v_mps += max(-ACCEL_MPS2 * dt_s, min(ACCEL_MPS2 * dt_s, command.linear_mps - self.v_mps))
        self.w_radps += max(-ANGULAR_ACCEL_RADPS2 * dt_s,
                            min(ANGULAR_ACCEL_RADPS2 * dt_s, command.angular_radps - self.w_radps))
        if self.mode == "blocked":
            self.v_mps = self.w_radps = 0.0
        wheels_ds, wheels_dth = self.v_mps * dt_s, self.w_radps * dt_s
        self.odom[2] += wheels_dth
        self.odom[0] += wheels_ds * math.cos(self.odom[2])
        self.odom[1] += wheels_ds * math.sin(self.odom[2])
        if self.mode == "free":
            self.yaw_rad += wheels_dth
            self.x_m += wheels_ds * math.cos(self.yaw_rad)
            self.y_m += wheels_ds * math.sin(self.yaw_rad)
        self.t_s += dt_s
        while self.next_fix_s <= self.t_s:
            noise = self.rng.normal(0.0, self.noise_m, 2)
            self.fix = PositionSample(self.x_m + float(noise[0]), self.y_m + float(noise[1]), self.next_fix_s)
            self.next_fix_s += FIX_S

    def odometry(self) -> Odometry:
        return Odometry(self.odom[0], self.odom[1], self.odom[2], self.t_s, self.v_mps, self.w_radps)


def run(plant: Plant, detector: ContactDetector, script: list[tuple[float, VelocityCommand]],
        until_s: float, *, events_stop: bool = True, odometry: bool = True,
        contact_at_s: float | None = None, contact_mode: str = "blocked") -> list[ContactEvent]:
    """Drive ``script`` ((start time, command) pairs) until ``until_s``; from ``contact_at_s``
    the plant is in ``contact_mode``. A contact stops the command (as the daemons do)."""
    events: list[ContactEvent] = []
    stopped = False
    while plant.t_s < until_s:
        if contact_at_s is not None and plant.t_s >= contact_at_s:
            plant.mode = contact_mode
        command = VelocityCommand()
        for start_s, scripted in script:
            if plant.t_s >= start_s:
                command = scripted
        if stopped:
            command = VelocityCommand()
        event = detector.update(plant.t_s, command, plant.odometry() if odometry else None, plant.fix)
        if event is not None:
            events.append(event)
            stopped = events_stop
        for _ in range(10):  # physics at 10x the loop rate
            plant.step(command, LOOP_S / 10)
    return events


def free_drive_script(seed: int, duration_s: float) -> list[tuple[float, VelocityCommand]]:
    """Random legs like the walker and an operator make: forward, reverse, turns, arcs, stops."""
    rng = np.random.default_rng(seed)
    script, t_s = [], 0.0
    while t_s < duration_s:
        kind = rng.integers(5)
        command = [VelocityCommand(0.4, 0.0), VelocityCommand(-0.2, 0.0), VelocityCommand(0.0, 0.8),
                   VelocityCommand(0.4, 0.6), VelocityCommand()][kind]
        script.append((t_s, command))
        t_s += float(rng.uniform(0.2, 3.0))
    return script


@pytest.mark.parametrize("seed", range(6))
def test_no_false_positive_driving_freely_with_2cm_noise(seed: int) -> None:
    plant = Plant(seed=seed)
    events = run(plant, ContactDetector(), free_drive_script(seed, 300.0), 300.0)
    assert events == []


def test_no_false_positive_with_4cm_noise() -> None:
    """Twice the documented noise still leaves the position evidence silent."""
    plant = Plant(noise_m=0.04, seed=11)
    assert run(plant, ContactDetector(), free_drive_script(11, 300.0), 300.0) == []


@pytest.mark.parametrize("speed_mps", [0.2, 0.4, 1.0])
def test_blocked_wheels_are_a_contact_within_a_second(speed_mps: float) -> None:
    plant = Plant(seed=1)
    events = run(plant, ContactDetector(), [(0.0, VelocityCommand(speed_mps, 0.0))], 10.0, contact_at_s=3.0)
    assert len(events) == 1 and events[0].evidence == "wheel"
    assert 3.0 < events[0].t_s <= 3.0 + 1.0 - LOOP_S  # stopped in the cycle it is found


def test_blocked_right_after_starting_is_found_once_the_wheels_had_time() -> None:
    plant = Plant(seed=2)
    events = run(plant, ContactDetector(), [(1.0, VelocityCommand(0.4, 0.0))], 5.0, contact_at_s=1.1)
    assert len(events) == 1 and 1.1 < events[0].t_s <= 1.1 + 1.0


def test_blocked_turn_in_place_is_a_contact() -> None:
    plant = Plant(seed=3)
    events = run(plant, ContactDetector(), [(0.0, VelocityCommand(0.0, 0.8))], 6.0, contact_at_s=2.0)
    assert len(events) == 1 and events[0].evidence == "wheel" and events[0].t_s <= 3.0


@pytest.mark.parametrize("seed", range(4))
def test_slipping_wheels_are_found_by_the_beacon_within_1_5_s(seed: int) -> None:
    plant = Plant(seed=seed)
    events = run(plant, ContactDetector(), [(0.0, VelocityCommand(0.4, 0.0))], 10.0,
                 contact_at_s=4.0, contact_mode="slip")
    assert len(events) == 1 and events[0].evidence == "position"
    assert 4.0 < events[0].t_s <= 4.0 + 1.5 - LOOP_S
    assert events[0].detail["expected_m"] >= ContactParams().min_expected_m


def test_without_odometry_the_command_says_how_far_it_should_have_gone() -> None:
    plant = Plant(seed=4)
    events = run(plant, ContactDetector(), [(0.0, VelocityCommand(0.4, 0.0))], 10.0, odometry=False,
                 contact_at_s=4.0, contact_mode="slip")
    assert len(events) == 1 and events[0].evidence == "position" and "from_command" in events[0].detail
    assert events[0].t_s <= 4.0 + 1.5


def test_the_path_length_of_noise_is_not_motion() -> None:
    """The old stall check's failure: pinned, 2 cm noise adds a metre of *path* every 2 s;
    the net displacement stays small, so pushing is found."""
    plant = Plant(seed=5)
    fixes: list[PositionSample] = []
    detector = ContactDetector()
    plant.mode = "slip"
    event = None
    while plant.t_s < 3.0 and event is None:
        event = detector.update(plant.t_s, VelocityCommand(0.4, 0.0), plant.odometry(), plant.fix)
        if plant.fix is not None and (not fixes or fixes[-1] is not plant.fix):
            fixes.append(plant.fix)
        for _ in range(10):
            plant.step(VelocityCommand(0.4, 0.0), LOOP_S / 10)
    path_m = sum(math.hypot(b.x_m - a.x_m, b.y_m - a.y_m) for a, b in itertools.pairwise(fixes))
    assert event is not None and event.evidence == "position"
    assert path_m > 0.2  # what the old check took for motion


def test_the_detector_starts_afresh_after_a_contact() -> None:
    plant = Plant(seed=6)
    detector = ContactDetector()
    events = run(plant, detector, [(0.0, VelocityCommand(0.4, 0.0))], 8.0, contact_at_s=2.0, events_stop=False)
    # still pushing: found again only after the evidence was rebuilt (settle + window each time)
    gaps = [b.t_s - a.t_s for a, b in itertools.pairwise(events)]
    assert len(events) >= 3 and min(gaps) >= detector.params.wheel_window_s
    assert detector.contacts == len(events)


def test_motor_current_is_optional_evidence() -> None:
    detector = ContactDetector(ContactParams(motor_current_a=20.0))
    event = None
    for i in range(60):  # the wheels turn at the command, but the motors draw 25 A
        t_s = i * LOOP_S
        odom = Odometry(0.4 * t_s, 0.0, 0.0, t_s, 0.4, 0.0)
        event = event or detector.update(t_s, VelocityCommand(0.4, 0.0), odom, None, (25.0, 24.0))
    assert event is not None and event.evidence == "current"
    quiet = ContactDetector()  # not configured: currents are ignored
    assert all(quiet.update(i * LOOP_S, VelocityCommand(0.4, 0.0),
                            Odometry(0.0, 0.0, 0.0, i * LOOP_S, 0.4, 0.0), None, (99.0, 99.0)) is None
               for i in range(60))


def test_stale_odometry_is_not_evidence_of_blocked_wheels() -> None:
    detector = ContactDetector()
    frozen = Odometry(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # a disconnected base keeps its old time
    assert all(detector.update(i * LOOP_S, VelocityCommand(0.4, 0.0), frozen) is None for i in range(90))


def test_params_come_from_the_config_with_units() -> None:
    config = load_config(None, ["contact.wheel_window_s=0.25", "contact.position_window_s=1.0"])
    params = ContactParams.from_config(config.contact)
    assert params.wheel_window_s == 0.25 and params.position_window_s == 1.0
    assert params.lookback_s >= params.position_window_s + params.position_average_s
    with pytest.raises(ValueError, match="wheel_ratio"):
        ContactParams(wheel_ratio=1.5)
