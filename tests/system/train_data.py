"""Small pose-dependent datasets for the training tests, written with the real DatasetWriter.

:func:`render_room` is a tiny ray caster: a camera at (x, y, yaw) in a 4 × 3 m room whose four
walls have their own colour and stripe period, so every image depends on position and heading
the way a real camera's does (wall height ~ 1/distance, colours by direction).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import numpy.typing as npt

from huskyloc.dataset import DatasetWriter, Sample

ROOM_M = (4.0, 3.0)
WALL_BGR = np.array([[40, 40, 200], [40, 180, 40], [200, 60, 40], [30, 200, 220]], dtype=np.float64)
STRIPES_PER_M = np.array([2.0, 3.0, 5.0, 1.5])


def render_room(x_m: float, y_m: float, yaw_rad: float, width: int = 64, height: int = 48,
                fov_rad: float = math.radians(90)) -> npt.NDArray[np.uint8]:
    angles = yaw_rad + fov_rad / 2 - np.arange(width) / (width - 1) * fov_rad
    dx, dy = np.cos(angles), np.sin(angles)
    big = 1e9
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.stack([np.where(dx < 0, -x_m / dx, big), np.where(dx > 0, (ROOM_M[0] - x_m) / dx, big),
                      np.where(dy < 0, -y_m / dy, big), np.where(dy > 0, (ROOM_M[1] - y_m) / dy, big)])
    wall = np.argmin(t, axis=0)
    dist = t[wall, np.arange(width)]
    along = np.where(wall < 2, y_m + dist * dy, x_m + dist * dx)
    stripe = np.floor(along * STRIPES_PER_M[wall]) % 2
    colour = WALL_BGR[wall] * (0.55 + 0.45 * stripe)[:, None]
    half = np.clip(0.5 * height / np.maximum(dist * np.cos(angles - yaw_rad), 1e-3), 0, height / 2)
    rows = np.abs(np.arange(height)[:, None] + 0.5 - height / 2)
    image = np.where((rows < half[None, :])[..., None], colour[None, :, :], 0.0)
    image[rows >= half[None, :]] = 90.0
    image[: height // 2][rows[: height // 2] >= half[None, :]] = 170.0
    return np.asarray(np.clip(image, 0, 255), dtype=np.uint8)


def write_room_dataset(root: Path, count: int, seed: int, name: str = "room") -> Path:
    rng = np.random.default_rng(seed)
    with DatasetWriter(root, mode="synthetic", name=name, fsync=False) as writer:
        writer.update_manifest(bounds={"x_min": 0.0, "y_min": 0.0, "x_max": ROOM_M[0], "y_max": ROOM_M[1]})
        for i in range(count):
            x_m, y_m = rng.uniform(0.3, ROOM_M[0] - 0.3), rng.uniform(0.3, ROOM_M[1] - 0.3)
            yaw_rad = rng.uniform(-math.pi, math.pi)
            writer.append(Sample(render_room(x_m, y_m, yaw_rad), x_m, y_m, yaw_rad, t_mono_s=float(i),
                                 t_unix_s=1.7e9 + i))
    return root
