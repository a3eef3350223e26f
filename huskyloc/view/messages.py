"""Pure builders: huskyloc values → Foxglove's own message types (``foxglove.messages``), so a
viewer (Foxglove, Lichtblick) shows them with its stock panels.

No I/O and no SDK state here: every function takes plain numbers (metres, radians, epoch
nanoseconds) and returns one message, which :mod:`huskyloc.view.publisher` logs.

Frames: ``map`` (the occupancy map's frame, DESIGN.md §4), ``base_link`` (the robot's centre,
x forward), ``camera`` (the camera's mount on the base), ``odom`` (the base's own odometry
frame: wheel odometry starts at 0 when the base powers up and is never in ``map``).

``grid_message(occupancy, t_ns)`` — cells are int8 (0 free, 100 occupied, -1 unknown, as ROS
``nav_msgs/OccupancyGrid``), row 0 at the map's lower edge (Foxglove's Grid convention; our
grid has row 0 at the top, so it is flipped).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from foxglove.messages import (
    Color,
    CompressedImage,
    FrameTransform,
    Grid,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    PackedElementField,
    PackedElementFieldNumericType,
    Point3,
    Pose,
    PoseInFrame,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector2,
    Vector3,
)

from huskyloc.occupancy import OccupancyMap

__all__ = [
    "BASE_FRAME",
    "CAMERA_FRAME",
    "COLORS",
    "LOG_LEVELS",
    "MAP_FRAME",
    "ODOM_FRAME",
    "STATUS_SCHEMA",
    "compressed_image",
    "frame_transform",
    "grid_message",
    "log_message",
    "path_entity",
    "points_entity",
    "pose_in_frame",
    "route_update",
    "scene_update",
    "timestamp",
    "yaw_quaternion",
]

MAP_FRAME = "map"
BASE_FRAME = "base_link"
CAMERA_FRAME = "camera"
ODOM_FRAME = "odom"

#: RGBA per thing drawn, so that every layout shows the same colours
COLORS: dict[str, tuple[float, float, float, float]] = {
    "waypoint": (1.0, 0.55, 0.0, 0.9),
    "planned": (0.2, 0.8, 0.2, 0.9),
    "truth": (0.1, 0.4, 1.0, 1.0),
    "estimate": (0.9, 0.1, 0.1, 1.0),
    "odometry": (0.6, 0.6, 0.6, 1.0),
    "sample": (0.6, 0.2, 0.8, 0.8),
}

#: structlog level name → foxglove.Log level
LOG_LEVELS: dict[str, LogLevel] = {
    "debug": LogLevel.Debug, "info": LogLevel.Info, "warning": LogLevel.Warning, "warn": LogLevel.Warning,
    "error": LogLevel.Error, "exception": LogLevel.Error, "critical": LogLevel.Fatal,
}

#: the JSON status channel's schema (what the daemons put in it; every field optional)
STATUS_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "huskyloc.Status",
    "properties": {
        "verb": {"type": "string", "description": "capture, nav or sim devices"},
        "state": {"type": "string", "description": "state machine state / navigator phase"},
        "waypoint": {"type": ["integer", "null"], "description": "current visit index"},
        "waypoint_name": {"type": ["string", "null"]},
        "distance_m": {"type": ["number", "null"], "description": "estimated distance to the waypoint"},
        "inference_s": {"type": ["number", "null"], "description": "localiser inference time"},
        "beacon_age_s": {"type": ["number", "null"], "description": "age of the newest beacon fix"},
        "samples": {"type": ["integer", "null"], "description": "capture: samples written"},
        "mode": {"type": ["string", "null"], "description": "capture: random-walk or teleop"},
        "base": {"type": ["object", "null"], "description": "base flags (e-stop, lockout, faults, battery)"},
    },
}


def timestamp(t_ns: int) -> Timestamp:
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return Timestamp(sec, nsec)


def yaw_quaternion(yaw_rad: float) -> Quaternion:
    """A rotation about +z (yaw counter-clockwise from +x, DESIGN.md §4)."""
    half = 0.5 * yaw_rad
    return Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))


def _pose(x_m: float, y_m: float, yaw_rad: float, z_m: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x_m, y=y_m, z=z_m), orientation=yaw_quaternion(yaw_rad))


def _color(name: str) -> Color:
    r, g, b, a = COLORS[name]
    return Color(r=r, g=g, b=b, a=a)


def pose_in_frame(x_m: float, y_m: float, yaw_rad: float, t_ns: int, frame_id: str = MAP_FRAME) -> PoseInFrame:
    return PoseInFrame(timestamp=timestamp(t_ns), frame_id=frame_id, pose=_pose(x_m, y_m, yaw_rad))


def frame_transform(parent: str, child: str, x_m: float, y_m: float, yaw_rad: float, t_ns: int,
                    z_m: float = 0.0) -> FrameTransform:
    return FrameTransform(timestamp=timestamp(t_ns), parent_frame_id=parent, child_frame_id=child,
                          translation=Vector3(x=x_m, y=y_m, z=z_m), rotation=yaw_quaternion(yaw_rad))


def compressed_image(jpeg: bytes, t_ns: int, frame_id: str = CAMERA_FRAME) -> CompressedImage:
    return CompressedImage(timestamp=timestamp(t_ns), frame_id=frame_id, data=jpeg, format="jpeg")


def grid_message(occupancy: OccupancyMap, t_ns: int) -> Grid:
    """The map as a Foxglove Grid in frame ``map``: one int8 field ``occupancy`` per cell."""
    cells = np.ascontiguousarray(np.flipud(occupancy.grid).astype(np.int8, copy=False))
    ox, oy, yaw = occupancy.origin
    width = occupancy.width_cells
    return Grid(timestamp=timestamp(t_ns), frame_id=MAP_FRAME, pose=_pose(ox, oy, yaw),
                column_count=width, cell_size=Vector2(x=occupancy.resolution_m, y=occupancy.resolution_m),
                row_stride=width, cell_stride=1,
                fields=[PackedElementField(name="occupancy", offset=0, type=PackedElementFieldNumericType.Int8)],
                data=cells.tobytes())


def path_entity(entity_id: str, points: Sequence[tuple[float, float]], t_ns: int, color: str,
                thickness_m: float = 0.03) -> SceneEntity:
    """A polyline in ``map`` (a driven or planned path)."""
    line = LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=thickness_m, color=_color(color),
                         points=[Point3(x=x, y=y, z=0.02) for x, y in points])
    return SceneEntity(timestamp=timestamp(t_ns), frame_id=MAP_FRAME, id=entity_id, lines=[line])


def points_entity(entity_id: str, points: Sequence[tuple[float, float]], t_ns: int, color: str,
                  diameter_m: float = 0.05) -> SceneEntity:
    """Small spheres at positions in ``map`` (captured samples)."""
    size = Vector3(x=diameter_m, y=diameter_m, z=diameter_m)
    spheres = [SpherePrimitive(pose=_pose(x, y, 0.0, 0.03), size=size, color=_color(color)) for x, y in points]
    return SceneEntity(timestamp=timestamp(t_ns), frame_id=MAP_FRAME, id=entity_id, spheres=spheres)


def route_update(waypoints: Sequence[tuple[float, float, str]], t_ns: int, radius_m: float) -> SceneUpdate:
    """The waypoints (discs of the distance tolerance, with their names) and the straight legs between them."""
    size = Vector3(x=2 * radius_m, y=2 * radius_m, z=0.02)
    spheres = [SpherePrimitive(pose=_pose(x, y, 0.0), size=size, color=_color("waypoint")) for x, y, _ in waypoints]
    texts = [TextPrimitive(pose=_pose(x, y, 0.0, 0.3), billboard=True, font_size=14.0, scale_invariant=True,
                           color=_color("waypoint"), text=name or str(i))
             for i, (x, y, name) in enumerate(waypoints)]
    waypoint_entity = SceneEntity(timestamp=timestamp(t_ns), frame_id=MAP_FRAME, id="waypoints",
                                  spheres=spheres, texts=texts)
    legs = path_entity("route", [(x, y) for x, y, _ in waypoints], t_ns, "waypoint", thickness_m=0.01)
    return SceneUpdate(entities=[waypoint_entity, legs])


def scene_update(entities: Sequence[SceneEntity]) -> SceneUpdate:
    return SceneUpdate(entities=list(entities))


def log_message(event: Mapping[str, Any], t_ns: int) -> Log:
    """One structlog event as a foxglove.Log: ``message`` is the event name and its key=value
    pairs (JSON values), ``name`` the logger's name."""
    fields = {k: v for k, v in event.items() if k not in ("event", "level", "logger", "timestamp", "_record",
                                                           "_from_structlog")}
    text = str(event.get("event", ""))
    if fields:
        text += " " + " ".join(f"{k}={json.dumps(v, default=str, allow_nan=True)}" for k, v in fields.items())
    level = LOG_LEVELS.get(str(event.get("level", "info")).lower(), LogLevel.Unknown)
    return Log(timestamp=timestamp(t_ns), level=level, message=text, name=str(event.get("logger", "huskyloc")))
