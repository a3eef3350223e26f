from __future__ import annotations

import itertools

import pytest

from huskyloc.train.schedule import LrSchedule

LR0, RATE = 1e-4, 0.9998


def test_staircase_decay_every_1000_iterations() -> None:
    schedule = LrSchedule(LR0, RATE, 1000)
    assert schedule.lr(0) == LR0
    assert schedule.lr(999) == LR0
    assert schedule.lr(1000) == pytest.approx(LR0 * RATE)
    assert schedule.lr(2500) == pytest.approx(LR0 * RATE ** 2)
    assert schedule.lr(100_000) == pytest.approx(LR0 * RATE ** 100)


def _play(schedule: LrSchedule, values: dict[int, float]) -> dict[str, list[int]]:
    """Feed a scripted validation sequence; collect where things happened."""
    events: dict[str, list[int]] = {"improved": [], "reset": [], "stop": []}
    for iteration in sorted(values):
        decision = schedule.on_validation(iteration, values[iteration])
        for name in events:
            if getattr(decision, name):
                events[name].append(iteration)
        if decision.stop:
            break
    return events


def _sequence(improving_until: int, end: int, every: int = 1000,
              again: dict[int, float] | None = None) -> dict[int, float]:
    values = {}
    for it in range(every, end + 1, every):
        values[it] = 1.0 / it if it <= improving_until else 1.0 / improving_until
    values.update(again or {})
    return values


def test_reset_after_10k_without_improvement_then_stop_after_10k_more() -> None:
    schedule = LrSchedule(LR0, RATE, 1000, reset_patience=10_000, stop_patience=10_000)
    values = _sequence(improving_until=5000, end=40_000)
    before = _play(schedule, {k: v for k, v in values.items() if k < 15_000})
    assert before["reset"] == [] and before["stop"] == []
    assert schedule.lr(14_999) == pytest.approx(LR0 * RATE ** 14)
    events = _play(schedule, {k: v for k, v in values.items() if k >= 15_000})
    assert before["improved"] == [1000, 2000, 3000, 4000, 5000] and events["improved"] == []
    assert events["reset"] == [15_000]
    assert events["stop"] == [25_000]
    # the reset restarts the decay from the initial value
    assert schedule.lr(15_000) == LR0
    assert schedule.lr(16_000) == pytest.approx(LR0 * RATE)


def test_improvement_after_a_reset_starts_a_new_plateau() -> None:
    schedule = LrSchedule(LR0, RATE, 1000, reset_patience=10_000, stop_patience=10_000)
    values = _sequence(improving_until=5000, end=60_000, again={17_000: 1e-6})
    values.update({it: 1e-6 for it in range(18_000, 60_001, 1000)})     # equal is not better
    events = _play(schedule, values)
    assert events["improved"] == [1000, 2000, 3000, 4000, 5000, 17_000]
    assert events["reset"] == [15_000, 27_000]
    assert events["stop"] == [37_000]
    assert schedule.resets == 2


def test_without_resets_stop_counts_from_the_best() -> None:
    schedule = LrSchedule(LR0, RATE, 1000, reset_patience=0, stop_patience=3000)
    events = _play(schedule, _sequence(improving_until=2000, end=20_000))
    assert events["reset"] == []
    assert events["stop"] == [5000]


def test_no_early_stop_when_disabled() -> None:
    schedule = LrSchedule(LR0, RATE, 1000, reset_patience=2000, stop_patience=0)
    events = _play(schedule, _sequence(improving_until=1000, end=50_000))
    assert events["stop"] == []
    assert events["reset"] == [3000]          # once per plateau


def test_min_delta_ignores_tiny_gains() -> None:
    schedule = LrSchedule(LR0, RATE, 1000, reset_patience=2000, stop_patience=2000, min_delta=0.01)
    events = _play(schedule, {1000: 1.0, 2000: 0.995, 3000: 0.991, 4000: 0.5, 5000: 0.499})
    assert events["improved"] == [1000, 4000]
    assert events["reset"] == [3000]


def test_state_round_trip_mid_plateau_gives_the_same_decisions() -> None:
    values = _sequence(improving_until=5000, end=40_000)
    reference = LrSchedule(LR0, RATE, 1000)
    expected = _play(reference, values)
    first = LrSchedule(LR0, RATE, 1000)
    _play(first, {k: v for k, v in values.items() if k <= 18_000})
    resumed = LrSchedule(LR0, RATE, 1000)
    resumed.load_state_dict(first.state_dict())
    rest = _play(resumed, {k: v for k, v in values.items() if k > 18_000})
    assert rest["stop"] == expected["stop"]
    assert resumed.lr(20_000) == reference.lr(20_000)


def test_bad_parameters_are_rejected() -> None:
    with pytest.raises(ValueError):
        LrSchedule(0.0)
    with pytest.raises(ValueError):
        LrSchedule(1e-4, 1.5)
    with pytest.raises(ValueError):
        LrSchedule(1e-4, RATE, 0)


def test_cosine_runs_from_lr0_to_lr_min_over_the_budget() -> None:
    schedule = LrSchedule(1e-3, kind="cosine", lr_min=1e-5)
    assert schedule.lr(0, 0.0) == pytest.approx(1e-3)
    assert schedule.lr(500, 0.5) == pytest.approx((1e-3 + 1e-5) / 2)
    assert schedule.lr(999, 1.0) == pytest.approx(1e-5)
    assert schedule.lr(2000, 1.7) == pytest.approx(1e-5)   # past the budget: the floor, never negative
    rates = [schedule.lr(i, i / 100) for i in range(101)]
    assert all(a >= b for a, b in itertools.pairwise(rates))


def test_cosine_never_resets_but_still_stops_early() -> None:
    schedule = LrSchedule(1e-3, 1.0, 1, reset_patience=2000, stop_patience=3000, kind="cosine", lr_min=0.0)
    events = _play(schedule, _sequence(improving_until=2000, end=20_000))
    assert events["reset"] == []
    assert events["stop"] == [5000]


def test_warmup_ramps_linearly_then_hands_over() -> None:
    schedule = LrSchedule(1e-3, 0.5, 1, kind="exp", warmup=4)
    assert [schedule.lr(i) for i in range(4)] == pytest.approx([1e-3 * 0.25, 0.5**1 * 1e-3 * 0.5,
                                                                0.5**2 * 1e-3 * 0.75, 0.5**3 * 1e-3])
    cosine = LrSchedule(1e-3, kind="cosine", lr_min=0.0, warmup=10)
    assert cosine.lr(4, 0.0) == pytest.approx(0.5e-3)
    assert cosine.lr(10, 0.0) == pytest.approx(1e-3)


def test_budget_progress_takes_the_further_of_iterations_and_minutes() -> None:
    schedule = LrSchedule(1e-3, kind="cosine", lr_min=0.0)
    assert schedule.budget_progress(250, 1000, 0.0, 0.0) == pytest.approx(0.25)
    assert schedule.budget_progress(250, 1000, 30.0, 1.0) == pytest.approx(0.5)     # the clock is further
    assert schedule.budget_progress(900, 1000, 30.0, 1.0) == pytest.approx(0.9)     # the iterations are
    assert schedule.budget_progress(2000, 1000, 0.0, 0.0) == 1.0


def test_a_resumed_cosine_counts_the_seconds_trained_before() -> None:
    first = LrSchedule(1e-3, kind="cosine", lr_min=0.0)
    first.trained_s = 60.0                       # a minute trained, then killed
    resumed = LrSchedule(1e-3, kind="cosine", lr_min=0.0)
    resumed.load_state_dict(first.state_dict())
    # resumed with --max-minutes 1: one minute before, one more to go, 30 s into it
    assert resumed.budget_progress(0, 10**6, 30.0, 1.0) == pytest.approx(0.75)
    legacy = {k: v for k, v in first.state_dict().items() if k != "trained_s"}   # saved before the cosine
    resumed.load_state_dict(legacy)
    assert resumed.trained_s == 0.0


def test_bad_cosine_parameters_are_rejected() -> None:
    with pytest.raises(ValueError, match="kind"):
        LrSchedule(1e-3, kind="linear")
    with pytest.raises(ValueError, match="lr_min"):
        LrSchedule(1e-3, kind="cosine", lr_min=1e-3)
    with pytest.raises(ValueError, match="warmup"):
        LrSchedule(1e-3, warmup=-1)
