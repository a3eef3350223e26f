"""Does a model belong to the map it is used on? (DESIGN.md §8.7)

:func:`check_model_map` compares a model's bounds and map fingerprints
(:class:`~huskyloc.model_meta.ModelMetadata`, ``huskyloc.maps``) with an occupancy map. The
fingerprint (:func:`map_fingerprint`) is sha256 over the classified grid (free / occupied /
unknown), its shape, resolution and origin (both rounded to 1e-6, so a map written to YAML and
read back, or a sim world's map and its written copy, give the same value).
:func:`dataset_map_reference` is what export records for each training dataset.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from huskyloc.model_meta import MapReference, ModelMetadata, PoseBounds

if TYPE_CHECKING:
    from huskyloc.occupancy import OccupancyMap

__all__ = ["BOUNDS_MARGIN_M", "MapCheck", "check_model_map", "dataset_map_reference", "map_fingerprint"]

#: How far the map's free area may reach beyond the model's bounds. A model trained on a
#: dataset without bounds in dataset.yaml is normalised over its samples' extent, which stops
#: short of the walls by about the robot's footprint radius plus the map's inflation margin.
BOUNDS_MARGIN_M = 0.5


def map_fingerprint(occupancy: OccupancyMap) -> str:
    """``"sha256:<hex>"`` of the classified grid, its shape, resolution and origin: equal for
    the same map however it was stored (YAML + PGM, a sim world's raster)."""

    def fixed(value: float) -> str:
        return f"{round(float(value), 6) + 0.0:.6f}"  # + 0.0: -0.0 and 0.0 are one origin

    grid = np.ascontiguousarray(occupancy.grid, dtype=np.int8)
    header = "huskyloc-map-v1 {}x{} res {} origin {}".format(
        grid.shape[0], grid.shape[1], fixed(occupancy.resolution_m), " ".join(fixed(v) for v in occupancy.origin))
    digest = hashlib.sha256(header.encode("ascii"))
    digest.update(grid.tobytes())
    return "sha256:" + digest.hexdigest()


def dataset_map_reference(root: str | Path) -> MapReference | None:
    """The map a dataset's ``dataset.yaml`` names (``map: PATH`` or ``map: {yaml: PATH}``),
    fingerprinted; None when it names none or the file is gone."""
    from huskyloc.dataset.info import manifest_map_path
    from huskyloc.dataset.reader import read_manifest
    from huskyloc.occupancy import OccupancyMap

    path = Path(root)
    manifest = read_manifest(path)
    map_path = manifest_map_path(path, manifest)
    if map_path is None or not map_path.is_file():
        return None
    name = str(manifest.get("name") or path.name)
    return MapReference(map_fingerprint(OccupancyMap.load(map_path)), map_path.stem, name)


@dataclass(frozen=True)
class MapCheck:
    """What :func:`check_model_map` found. ``problems``: reasons the model does not belong to
    the map (refuse); ``notes``: what could not be checked (warn)."""

    map_fingerprint: str
    problems: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        return not self.problems


def _free_extent(occupancy: OccupancyMap) -> PoseBounds | None:
    """The rectangle holding every known-free cell (cell edges, map frame)."""
    rows, cols = np.nonzero(occupancy.free_mask())
    if rows.size == 0:
        return None
    half = occupancy.resolution_m / 2.0
    xs, ys = occupancy.cell_to_world(rows, cols)
    return PoseBounds(float(xs.min()) - half, float(ys.min()) - half, float(xs.max()) + half, float(ys.max()) + half)


def check_model_map(meta: ModelMetadata, occupancy: OccupancyMap, *,
                    points: Iterable[tuple[float, float]] = (), margin_m: float = BOUNDS_MARGIN_M) -> MapCheck:
    """Does a model with ``meta`` belong to ``occupancy``?

    * identity: when the model records its training maps, the map's fingerprint must be one
      of them (a model without fingerprints gets a note instead: bounds only);
    * bounds: the map's free area must lie within the model's bounds grown by ``margin_m``
      (the localiser cannot report a pose outside its bounds);
    * ``points`` (waypoints) must lie within the model's bounds themselves.
    """
    fingerprint = map_fingerprint(occupancy)
    problems: list[str] = []
    notes: list[str] = []
    if meta.maps:
        if fingerprint not in {m.fingerprint for m in meta.maps}:
            trained = ", ".join(m.describe() for m in meta.maps)
            problems.append(f"trained on map {trained}, not on this map ({fingerprint[:19]})")
    else:
        notes.append("the model records no map fingerprint (exported before huskyloc stored one): "
                     "checked its bounds only")
    extent = _free_extent(occupancy)
    if extent is not None:
        corners_inside = meta.bounds.contains([extent.x_min, extent.x_max], [extent.y_min, extent.y_max], margin_m)
        if not bool(np.all(corners_inside)):
            problems.append(f"the map's free area ({extent.describe()}) is not inside the model's bounds "
                            f"({meta.bounds.describe()}, {margin_m:g} m margin)")
    outside = [(x, y) for x, y in points if not bool(meta.bounds.contains(x, y))]
    if outside:
        shown = ", ".join(f"({x:.2f}, {y:.2f})" for x, y in outside[:3])
        problems.append(f"{len(outside)} waypoint(s) outside the model's bounds ({meta.bounds.describe()}): {shown}")
    return MapCheck(fingerprint, tuple(problems), tuple(notes))
