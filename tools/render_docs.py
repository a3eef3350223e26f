"""Make the pictures in docs/img/: one camera frame per shipped world and its occupancy map
(the map with the camera pose of that frame drawn on it as an arrow).

    MUJOCO_GL=egl .venv/bin/python tools/render_docs.py [--out docs/img]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

#: world -> (x_m, y_m, yaw_deg) of the pictured view
VIEWS = {"cabin": (4.6, 4.6, 160.0), "apartment": (6.5, 4.5, -150.0), "warehouse": (16.6, 9.0, 80.0)}
VIEW_SIZE = (480, 360)
#: map pixels per cell (the warehouse's 30 x 40 m map is large as it is)
MAP_SCALE = {"cabin": 3, "apartment": 3, "warehouse": 1}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default=str(REPO / "docs" / "img"))
    args = parser.parse_args(argv)
    import cv2

    from drivers.sim.world import WorldOptions, open_world

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name, (x, y, yaw_deg) in VIEWS.items():
        with open_world(REPO / "config" / "worlds" / f"{name}.yaml", WorldOptions(realtime_factor=0)) as world:
            yaw = math.radians(yaw_deg)
            if not world.pose_free(x, y, yaw):
                raise SystemExit(f"{name}: the pictured pose ({x}, {y}) is not free")
            view = world.render(x, y, yaw, width=VIEW_SIZE[0], height=VIEW_SIZE[1])
            cv2.imwrite(str(out / f"{name}-view.png"), view)
            grid = world.occupancy()
            pixels = cv2.cvtColor(grid.pixels, cv2.COLOR_GRAY2BGR)
            scale = MAP_SCALE[name]
            pixels = cv2.resize(pixels, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
            ox, oy = grid.origin_xy
            h = grid.pixels.shape[0]

            def px(xm: float, ym: float) -> tuple[int, int]:
                col = (xm - ox) / grid.resolution_m  # noqa: B023 - used in this iteration only
                row = h - (ym - oy) / grid.resolution_m  # noqa: B023
                return round(col * scale), round(row * scale)  # noqa: B023

            tip = (x + 0.8 * math.cos(yaw), y + 0.8 * math.sin(yaw))
            cv2.arrowedLine(pixels, px(x, y), px(*tip), (0, 0, 220), 3, cv2.LINE_AA, tipLength=0.35)
            cv2.circle(pixels, px(x, y), 5, (0, 0, 220), -1, cv2.LINE_AA)
            cv2.imwrite(str(out / f"{name}-map.png"), pixels)
            print(out / f"{name}-view.png")
            print(out / f"{name}-map.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
