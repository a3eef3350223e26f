"""dataset info (counts, sessions, coverage) and dataset plot."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from huskyloc.cli import main
from huskyloc.dataset import DatasetWriter, Sample
from huskyloc.dataset.info import compute_coverage, dataset_info
from huskyloc.occupancy import FREE, OCCUPIED, OccupancyMap

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def room_map(tmp_path: Path) -> Path:
    """A 4 x 2 m room at 0.05 m with walls all round, origin (-1, -1)."""
    grid = np.full((40, 80), FREE, np.int8)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = OCCUPIED
    return OccupancyMap(grid=grid, resolution_m=0.05, origin=(-1.0, -1.0, 0.0)).save(tmp_path / "room.yaml")


def write(root: Path, poses: list[tuple[float, float, float]], *, mode: str = "random-walk",
          manifest: dict[str, object] | None = None) -> None:
    with DatasetWriter(root, mode=mode, fsync=False, manifest=manifest) as writer:
        for k, (x, y, yaw) in enumerate(poses):
            writer.append(Sample(np.zeros((8, 8, 3), np.uint8), x, y, yaw, t_mono_s=float(k), t_unix_s=1000.0 + k))


def test_grid_coverage_counts_occupied_cells_and_yaw_bins() -> None:
    # four samples in the four 0.5 m cells of a 1 x 1 m box; two headings
    poses = np.array([[0.1, 0.1, 0.0], [0.9, 0.1, 0.0], [0.1, 0.9, math.pi / 2], [0.2, 0.2, 0.0]])
    coverage = compute_coverage(poses, bounds=(0.0, 0.0, 1.0, 1.0))
    assert coverage.basis == "grid" and coverage.cells == 4
    assert coverage.position_pct == pytest.approx(75.0)
    assert coverage.yaw_pct == pytest.approx(100 * 2 / 36)
    assert coverage.pose_pct == pytest.approx(100 * 3 / (4 * 8))


def test_map_coverage_is_free_cells_near_a_sample(tmp_path: Path) -> None:
    occupancy = OccupancyMap.load(room_map(tmp_path))
    free = int(occupancy.free_mask().sum())
    one = compute_coverage(np.array([[1.0, 0.0, 0.0]]), occupancy=occupancy)
    # a 0.5 m disc of 0.05 m cells around one sample: about pi * 10^2 cells
    assert one.basis == "map" and one.cells == free
    assert one.position_pct == pytest.approx(100 * math.pi * 100 / free, rel=0.1)
    xs, ys = np.meshgrid(np.arange(-0.8, 3.0, 0.4), np.arange(-0.8, 1.0, 0.4))
    dense = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    assert compute_coverage(dense, occupancy=occupancy).position_pct == pytest.approx(100.0)
    outside = compute_coverage(np.array([[50.0, 50.0, 0.0]]), occupancy=occupancy)
    assert outside.position_pct == 0.0


def test_info_reports_counts_sessions_bounds_and_uses_the_manifest_map(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    map_path = room_map(tmp_path)
    write(root, [(0.0, 0.0, 0.0), (0.5, 0.0, 0.0), (1.0, 0.5, 1.0)], manifest={"map": str(map_path)})
    write(root, [(2.0, 0.5, -1.0), (2.5, 0.5, 3.0)], mode="teleop")
    info = dataset_info(root)
    assert info.samples == 5 and info.images == 5 and not info.problems
    assert [(s.session, s.mode, s.samples) for s in info.sessions] == [(0, "random-walk", 3), (1, "teleop", 2)]
    assert info.sessions[0].duration_s == pytest.approx(2.0) and info.sessions[0].rate_hz == pytest.approx(1.0)
    assert info.modes == {"random-walk": 3, "teleop": 2}
    assert info.bounds == pytest.approx((0.0, 0.0, 2.5, 0.5))
    assert info.coverage is not None and info.coverage.basis == "map"
    assert info.map_path == str(map_path)
    assert info.spacing_median_m == pytest.approx(0.5)
    text = info.format_text()
    assert "samples      5" in text and "coverage     position" in text and "consistent" in text


def test_info_on_a_damaged_dataset_counts_good_rows_and_says_so(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    write(root, [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)])
    (root / "images/000001.jpg").unlink()
    info = dataset_info(root)
    assert info.samples == 1 and info.rows_total == 2 and info.problems["missing_image"] == 1
    assert info.coverage is not None and info.coverage.basis == "grid"


def test_cli_info_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = tmp_path / "ds"
    write(root, [(0.0, 0.0, 0.0), (1.0, 1.0, 2.0)])
    assert main(["dataset", "info", str(root), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["samples"] == 2 and data["consistent"] and data["coverage"]["basis"] == "grid"
    assert main(["dataset", "info", str(root), "--map", str(tmp_path / "none.yaml")]) == 2


@pytest.mark.timeout(60)
def test_plot_with_and_without_a_map(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = tmp_path / "ds"
    rng = np.random.default_rng(0)
    occupancy = OccupancyMap.load(room_map(tmp_path))
    points = occupancy.sample_free(rng, 60)
    write(root, [(float(x), float(y), float(rng.uniform(-math.pi, math.pi))) for x, y in points])
    with_map = tmp_path / "with-map.png"
    assert main(["dataset", "plot", str(root), "--out", str(with_map), "--map", str(tmp_path / "room.yaml")]) == 0
    assert capsys.readouterr().out.strip() == str(with_map)
    plain = tmp_path / "plain.png"
    assert main(["dataset", "plot", str(root), "--out", str(plain), "--max-arrows", "10"]) == 0
    for path in (with_map, plain):
        data = path.read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 10_000
    import cv2

    image = cv2.imread(str(with_map))
    assert image is not None and image.shape[1] > image.shape[0]  # map panel + histogram side by side

    def wall_pixels(png: Path) -> int:  # the map's occupied cells are drawn dark grey (0.15)
        pixels = cv2.imread(str(png)).astype(int)
        return int((np.abs(pixels - 38) <= 6).all(axis=2).sum())
    assert wall_pixels(with_map) > 20 * max(1, wall_pixels(plain))
    # missing parent folders are made (issue 11 §3); a path under a file is refused before drawing
    assert main(["dataset", "plot", str(root), "--out", str(tmp_path / "no/such/dir.png")]) == 0
    assert (tmp_path / "no/such/dir.png").read_bytes().startswith(PNG_MAGIC)
    assert main(["dataset", "plot", str(root), "--out", str(with_map / "under-a-file.png")]) == 2
