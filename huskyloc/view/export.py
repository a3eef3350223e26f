"""``huskyloc dataset export-mcap D --out F.mcap``: a dataset (DESIGN.md §5) as an MCAP recording
with the live view's channels: every image on ``/camera/image`` (the JPEG as stored, not
re-encoded), its pose on ``/pose/truth`` and ``/tf``, its position on ``/scene/samples``, and the
dataset's map (``dataset.yaml``'s ``map``, or ``--map``) on ``/map``.

Message times are the samples' ``t_unix_s`` (a dataset's sessions each have their own monotonic
clock; wall time orders them all), so the recording's metadata ``huskyloc.clock`` says
``wall_minus_mono_ns: 0``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import structlog

from huskyloc.errors import InputError
from huskyloc.view.publisher import ViewPublisher
from huskyloc.view.settings import ViewSettings

__all__ = ["ExportResult", "export_dataset_mcap"]

log = structlog.get_logger(__name__)


@dataclass(frozen=True)
class ExportResult:
    path: Path
    samples: int
    map_path: Path | None


def export_dataset_mcap(root: str | Path, out: str | Path, *, map_path: str | Path | None = None,
                        overwrite: bool = False) -> ExportResult:
    """Write ``out``; :class:`InputError` (exit 2) for a missing dataset/map or an existing ``out``."""
    from huskyloc.dataset import read_dataset
    from huskyloc.dataset.info import manifest_map_path
    from huskyloc.occupancy import OccupancyMap

    dataset = read_dataset(root)
    out_path = Path(out)
    if out_path.exists() and not overwrite:
        raise InputError(f"{out_path}: already exists (an export never overwrites a recording)")
    chosen = Path(map_path) if map_path is not None else manifest_map_path(dataset.root, dataset.manifest)
    occupancy = OccupancyMap.load(chosen) if chosen is not None else None
    rows = sorted(dataset.rows, key=lambda r: (r.t_unix_s, r.index))
    for row in rows:  # every image is there before the file is started
        if not dataset.image_path(row).is_file():
            raise InputError(f"{dataset.image_path(row)}: missing image (row {row.index}; "
                             "run `huskyloc dataset check --repair`)")
    settings = ViewSettings(enabled=False, record=True)
    publisher = ViewPublisher(settings, mcap_path=out_path, verb="dataset export-mcap", primary_pose="truth",
                              overwrite=overwrite, blocking=True, wall_minus_mono_ns=0)
    try:
        if occupancy is not None and rows:
            publisher.occupancy(occupancy, t_mono_s=rows[0].t_unix_s)
        for row in rows:
            t_s = row.t_unix_s
            publisher.camera_jpeg(dataset.image_path(row).read_bytes(), t_s)
            publisher.pose("truth", row.x_m, row.y_m, row.yaw_rad, t_s)
            publisher.sample(row.x_m, row.y_m, t_s)
    finally:
        publisher.close()
    log.info("dataset.exported_mcap", dataset=str(dataset.root), out=str(out_path), samples=len(rows),
             map=str(chosen) if chosen else None)
    return ExportResult(out_path, len(rows), chosen)
