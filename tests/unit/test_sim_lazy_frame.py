"""The sim camera renders a frame only when somebody looks at its image: capture decides its
trigger on the pose alone, and most frames trigger nothing (issue 13 §4)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

from drivers.sim.devices import LazyFrame, SimBase, SimCamera
from drivers.sim.spec import parse_world
from drivers.sim.world import WorldOptions, open_world
from drivers.types import Frame

ROOM = {
    "name": "lazy_room",
    "outline": [[0, 0], [6, 0], [6, 5], [0, 5]],
    "materials": {"wall": {"texture": "noise", "rgb1": [0.7, 0.6, 0.5], "rgb2": [0.5, 0.5, 0.6]}},
    "outline_materials": "wall",
    "floor_material": "wall",
    "lights": [{"pos": [3, 2.5, 2.4]}],
    "robot": {"start": [2.0, 2.5, 0.0]},
}


def test_frames_render_on_first_look_once_at_the_pose_of_their_time() -> None:
    with open_world(parse_world(ROOM, "<lazy>"), WorldOptions(realtime_factor=0)) as world, \
            SimBase(world) as base, SimCamera(world, width=32, height=24, fps=10.0) as camera:
        renderer = world.renderer
        base.set_velocity(0.0, 1.0)  # turning: every frame sees another view
        frames = []
        for _ in range(5):
            base.set_velocity(0.0, 1.0)
            frames.append(camera.read())
        assert renderer.frames_rendered == 0  # read, not looked at
        assert all(isinstance(f, Frame) and isinstance(f, LazyFrame) and not f.rendered for f in frames)
        third = frames[2]
        image = third.image_bgr
        assert renderer.frames_rendered == 1 and third.rendered
        assert third.image_bgr is image and renderer.frames_rendered == 1  # once
        assert image.shape == (24, 32, 3) and image.dtype == np.uint8
        pose = world.pose_at(third.t_mono_s)
        expected = world.render(pose.x_m, pose.y_m, pose.yaw_rad, width=32, height=24)
        assert np.array_equal(image, expected)
        assert not np.array_equal(frames[0].image_bgr, frames[4].image_bgr)
