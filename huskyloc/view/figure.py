"""A picture of a recording, laid out like a Foxglove layout (3D panel, Image panel, Plot
panel), drawn with matplotlib from what the MCAP file holds (read with
:mod:`huskyloc.view.readback`, not the SDK): the ``/map`` grid, the ``/scene/route`` waypoints,
the ``/scene/driven`` paths, the ``/pose/estimate`` points, the newest ``/camera/image`` and
``/status.distance_m`` over time. The [plot] and dev extras are needed.

``python -c "from huskyloc.view.figure import plot_recording; plot_recording('run.mcap', 'view.png')"``
"""

from __future__ import annotations

import base64
from pathlib import Path
from typing import Any

import numpy as np

from huskyloc.view.readback import Recording, read_recording

__all__ = ["plot_recording"]


def _grid(message: dict[str, Any]) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    width = int(message["column_count"])
    cells = np.frombuffer(base64.b64decode(message["data"]), np.int8).reshape(-1, width)
    size = float(message["cell_size"]["x"])
    ox, oy = message["pose"]["position"]["x"], message["pose"]["position"]["y"]
    shade = np.full(cells.shape, 0.72)
    shade[cells == 0] = 1.0
    shade[cells == 100] = 0.15
    return shade, (ox, ox + width * size, oy, oy + cells.shape[0] * size)


def _lines(rec: Recording, prefix: str) -> list[np.ndarray]:
    out = []
    for message in rec.messages.get("/scene/driven", []):
        for entity in message.fields["entities"]:
            if entity["id"].startswith(prefix) and not entity["id"].endswith("/all"):
                for line in entity["lines"]:
                    out.append(np.array([[p.get("x", 0.0), p.get("y", 0.0)] for p in line["points"]]))
    return out


def plot_recording(mcap: str | Path, out: str | Path, *, title: str | None = None) -> Path:
    import cv2
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    rec = read_recording(mcap)
    fig = plt.figure(figsize=(12, 6.5))
    scene = fig.add_axes((0.03, 0.08, 0.52, 0.84))
    image_ax = fig.add_axes((0.6, 0.5, 0.37, 0.42))
    plot_ax = fig.add_axes((0.63, 0.08, 0.34, 0.32))
    if rec.messages.get("/map"):
        shade, extent = _grid(rec.messages["/map"][-1].fields)
        scene.imshow(shade, cmap="gray", vmin=0, vmax=1, origin="lower", extent=extent, interpolation="nearest")
    for prefix, color, label in (("driven_true", "tab:blue", "true (beacon)"),
                                 ("driven_estimated", "tab:red", "believed")):
        for k, line in enumerate(_lines(rec, prefix)):
            scene.plot(line[:, 0], line[:, 1], color=color, lw=1.2, label=label if k == 0 else None)
    estimates = [m.fields["pose"]["position"] for m in rec.messages.get("/pose/estimate", [])]
    if estimates:
        scene.scatter([p.get("x", 0.0) for p in estimates], [p.get("y", 0.0) for p in estimates], s=10,
                      color="black", zorder=3, label="estimates")
    for message in rec.messages.get("/scene/route", [])[-1:]:
        for entity in message.fields["entities"]:
            if entity["id"] != "waypoints":
                continue
            for sphere, text in zip(entity["spheres"], entity["texts"], strict=False):
                x, y = sphere["pose"]["position"].get("x", 0.0), sphere["pose"]["position"].get("y", 0.0)
                radius = sphere["size"]["x"] / 2
                scene.add_patch(Circle((x, y), radius, color="tab:orange", alpha=0.25))
                scene.annotate(text["text"], (x, y), fontsize=8, ha="center")
    scene.set_aspect("equal")
    scene.set_title("3D: /map, /scene/route, /scene/driven, /pose/estimate", fontsize=9)
    scene.legend(loc="lower right", fontsize=8)
    frames = rec.messages.get("/camera/image", [])
    if frames:
        jpeg = np.frombuffer(base64.b64decode(frames[-1].fields["data"]), np.uint8)
        image = cv2.imdecode(jpeg, cv2.IMREAD_COLOR)
        if image is not None:
            image_ax.imshow(image[:, :, ::-1])
    else:
        image_ax.text(0.5, 0.5, "no /camera/image in this recording\n(a beacon run reads no frames)",
                      ha="center", va="center", fontsize=9, transform=image_ax.transAxes)
    image_ax.set_title("Image: /camera/image (newest)", fontsize=9)
    image_ax.axis("off")
    status = [(m.log_time_ns, float(m.fields["distance_m"])) for m in rec.messages.get("/status", [])
              if m.fields.get("distance_m") is not None]
    if status:
        t0 = status[0][0]
        plot_ax.plot([(t - t0) / 1e9 for t, _ in status], [d for _, d in status], color="tab:green", lw=1)
    plot_ax.set_xlabel("s", fontsize=8)
    plot_ax.set_title("Plot: /status.distance_m", fontsize=9)
    fig.suptitle(title or f"{Path(mcap).name}: {sum(len(v) for v in rec.messages.values())} messages on "
                 f"{len(rec.channels)} channels", fontsize=10)
    out_path = Path(out)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=90)
    plt.close(fig)
    return out_path
