"""Small sim worlds for device tests (parsed with ``drivers.sim.spec.parse_world``)."""

from __future__ import annotations

from typing import Any

__all__ = ["CRATE_ROOM"]

#: 10 x 6 m, one red crate at (8, 3); the robot starts at (2, 3) facing it
CRATE_ROOM: dict[str, Any] = {
    "name": "room",
    "outline": [[0, 0], [10, 0], [10, 6], [0, 6]],
    "materials": {"red": {"rgb": [0.9, 0.05, 0.05]}},
    "objects": [{"type": "box", "name": "crate", "center": [8.0, 3.0], "size": [0.6, 0.6, 1.0], "material": "red"}],
    "robot": {"start": [2.0, 3.0, 0.0]},
}
