from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from huskyloc.metrics import orientation_errors_deg, percentile, pose_errors, position_errors_m, summarise


def test_position_error_is_euclidean() -> None:
    true = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    pred = np.array([[3.0, 4.0, 2.0], [1.0, 1.0, 0.0]])
    assert position_errors_m(true, pred).tolist() == [5.0, 0.0]


@pytest.mark.parametrize(("true_deg", "pred_deg", "expected_deg"), [
    (179.0, -179.0, 2.0),      # across the ±180° seam
    (-170.0, 170.0, 20.0),
    (0.0, 180.0, 180.0),       # the largest possible error
    (10.0, 370.0, 0.0),        # a full turn is no error
    (-90.0, 90.0, 180.0),
    (45.0, 30.0, 15.0),
    (180.0, -180.0, 0.0),
])
def test_orientation_error_wraps(true_deg: float, pred_deg: float, expected_deg: float) -> None:
    got = orientation_errors_deg([math.radians(true_deg)], [math.radians(pred_deg)])
    assert got[0] == pytest.approx(expected_deg, abs=1e-9)


@given(st.floats(-20.0, 20.0), st.floats(-20.0, 20.0), st.integers(-3, 3))
def test_orientation_error_range_symmetry_and_turn_invariance(a: float, b: float, turns: int) -> None:
    forward = orientation_errors_deg([a], [b])[0]
    assert 0.0 <= forward <= 180.0
    assert orientation_errors_deg([b], [a])[0] == pytest.approx(forward, abs=1e-7)
    assert orientation_errors_deg([a], [b + 2 * math.pi * turns])[0] == pytest.approx(forward, abs=1e-6)


def test_summary_against_hand_computed_values() -> None:
    stats = summarise([1.0, 2.0, 3.0, 4.0])
    assert stats.mean == 2.5
    assert stats.std == pytest.approx(math.sqrt(1.25))          # population std
    assert stats.median == 2.5
    assert stats.max == 4.0
    assert stats.rmse == pytest.approx(math.sqrt(7.5))          # sqrt((1+4+9+16)/4)
    assert stats.p95 == pytest.approx(3.85)                     # 3 + 0.85 * (4 - 3)


def test_pose_errors_json_shape_and_within_shares() -> None:
    true = np.zeros((5, 3))
    pred = np.array([[0.05, 0, 0], [0.06, 0.08, 0], [0.2, 0, 0], [0, 0.3, 0], [0.6, 0, math.pi / 2]])
    result = pose_errors(true, pred).to_dict()
    assert result["count"] == 5
    assert set(result["position_m"]) == {"mean", "std", "median", "max", "rmse", "p95"}
    assert set(result["orientation_deg"]) == {"mean", "std", "median", "max", "rmse", "p95"}
    assert result["within_m"] == {"0.10": 0.4, "0.25": 0.6, "0.50": 0.8}   # 0.1 m itself counts as within
    assert result["position_m"]["max"] == pytest.approx(0.6)
    assert result["orientation_deg"]["mean"] == pytest.approx(18.0)


def test_empty_input_gives_nulls_not_nan() -> None:
    result = pose_errors(np.zeros((0, 3)), np.zeros((0, 3))).to_dict()
    assert result["count"] == 0
    assert all(v is None for v in result["position_m"].values())


def test_mismatched_shapes_are_rejected() -> None:
    with pytest.raises(ValueError, match="rows"):
        position_errors_m(np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        pose_errors(np.zeros((2, 2)), np.zeros((2, 2)))


def test_percentile_interpolates_linearly_between_ranks() -> None:
    """The one convention (numpy 'linear', Hyndman & Fan type 7): rank p/100 * (n - 1)."""
    values = [4.0, 1.0, 3.0, 2.0]  # order does not matter
    assert percentile(values, 0.0) == 1.0 and percentile(values, 100.0) == 4.0
    assert percentile(values, 50.0) == 2.5  # the median, between the middle two
    assert percentile(values, 25.0) == 1.75  # rank 0.75: three quarters from 1 to 2
    assert percentile(list(range(101)), 99.0) == 99.0
    assert percentile([7.0], 99.0) == 7.0
    assert math.isnan(percentile([], 50.0))
    with pytest.raises(ValueError, match="percent must be in"):
        percentile(values, 99.5 * 2)
    assert summarise(np.arange(21.0)).p95 == percentile(np.arange(21.0), 95.0) == 19.0

