"""Pure camera-mode logic: FOURCC codes, negotiated-mode checks, timestamp choice."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.camera.mode import (
    CameraMode,
    TimestampSelector,
    fourcc_code,
    fourcc_text,
    frames_missed,
    mode_problems,
)


@given(st.text(alphabet=st.characters(min_codepoint=33, max_codepoint=126), min_size=4, max_size=4))
def test_fourcc_round_trip(text: str) -> None:
    assert fourcc_text(fourcc_code(text)) == text


def test_fourcc_matches_opencv() -> None:
    cv2 = pytest.importorskip("cv2")
    assert fourcc_code("MJPG") == cv2.VideoWriter_fourcc(*"MJPG")
    assert fourcc_text(0) == ""


@pytest.mark.parametrize("bad", ["MJP", "MJPEG", "MJ\x00G", "ÄBCD"])
def test_bad_fourcc_rejected(bad: str) -> None:
    with pytest.raises(ValueError):
        fourcc_code(bad)


ASKED = CameraMode(640, 480, 30.0, "MJPG")


def test_exact_mode_has_no_problems() -> None:
    assert mode_problems(ASKED, CameraMode(640, 480, 30.0, "MJPG")) == []


def test_ntsc_rate_and_unknown_values_are_accepted() -> None:
    assert mode_problems(ASKED, CameraMode(640, 480, 29.97, "MJPG")) == []
    assert mode_problems(ASKED, CameraMode(640, 480, 0.0, "")) == []


def test_every_mismatch_is_named() -> None:
    problems = mode_problems(ASKED, CameraMode(320, 240, 15.0, "YUYV"))
    assert len(problems) == 3
    assert "320x240 instead of 640x480" in problems[0]
    assert "YUYV instead of MJPG" in problems[1]
    assert "15 fps instead of 30" in problems[2]


def test_kernel_stamps_used_after_probe_when_plausible() -> None:
    selector = TimestampSelector("auto", probe_frames=3, max_latency_s=1.0)
    chosen = [selector.choose(100.0 + k / 30 + 0.004, 100.0 + k / 30) for k in range(6)]
    assert [c.source for c in chosen] == ["grab", "grab", "kernel", "kernel", "kernel", "kernel"]
    assert chosen[3].t_mono_s == pytest.approx(100.1)
    times = [c.t_mono_s for c in chosen]
    assert times == sorted(times) and len(set(times)) == len(times)


def test_media_position_is_never_taken_for_a_clock() -> None:
    # a video file's POS_MSEC (0, 33, 66 ms) against a monotonic clock at 5000 s
    selector = TimestampSelector("auto", probe_frames=2)
    chosen = [selector.choose(5000.0 + k / 30, k / 30) for k in range(10)]
    assert {c.source for c in chosen} == {"grab"}
    assert chosen[4].t_mono_s == pytest.approx(5000.0 + 4 / 30)


def test_kernel_stamp_after_grab_falls_back_for_the_connection() -> None:
    selector = TimestampSelector("auto", probe_frames=1)
    assert selector.choose(10.01, 10.0).source == "kernel"
    assert selector.choose(10.02, 10.5).source == "grab"  # CLOCK_REALTIME or a jump: distrust
    assert selector.choose(10.05, 10.04).source == "grab"
    selector.reset()
    assert selector.choose(11.01, 11.0).source == "kernel"


def test_grab_mode_ignores_kernel_stamps() -> None:
    selector = TimestampSelector("grab", probe_frames=1)
    assert selector.choose(10.01, 10.0).source == "grab"
    with pytest.raises(ValueError):
        TimestampSelector("exposure")


@pytest.mark.parametrize(("gap_s", "missed"), [(1 / 30, 0), (1.4 / 30, 0), (2 / 30, 1), (5 / 30, 4)])
def test_frames_missed_from_driver_stamp_gaps(gap_s: float, missed: int) -> None:
    assert frames_missed(10.0, 10.0 + gap_s, 30.0) == missed
    assert frames_missed(10.0, 10.0 + gap_s, 0.0) == 0
