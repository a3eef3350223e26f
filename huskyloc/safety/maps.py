"""The occupancy map a verb drives on, loaded once (DESIGN.md §8.4): ``map.path`` (a ROS
map_server YAML) if configured, else — where the devices a verb opens include a simulated one —
the simulated world's own map, rasterised from its world file alone (no MuJoCo, so it is known
before any device opens; the same raster the opened world gives, and the same cells as the map
``huskyloc sim map`` writes from it: map_server's thresholds of the written YAML).

``place = load_map(config)``: ``place.occupancy``, ``place.name`` (what a dataset's or model's
place is called: the map file's stem, or the world's name), ``place.source`` (for messages).
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path

from huskyloc.config import Config
from huskyloc.occupancy import OccupancyMap

__all__ = ["DEVICE_KINDS", "PlaceMap", "load_map", "uses_sim_world"]

DEVICE_KINDS = ("base", "beacon", "camera")


@dataclass(frozen=True)
class PlaceMap:
    occupancy: OccupancyMap
    #: the place's name: ``map.path``'s stem, else the sim world's name
    name: str
    #: where it came from: the map file, or ``sim world NAME``
    source: str


def uses_sim_world(config: Config, opens: Collection[str] = DEVICE_KINDS) -> bool:
    """Whether opening the devices ``opens`` (of base, beacon, camera) opens the simulated
    world (the rule :func:`huskyloc.devices.open_devices` follows)."""
    backends = {"base": config.base.backend, "beacon": config.beacon.backend, "camera": config.camera.backend}
    return any(backends[kind] == "sim" for kind in opens)


def load_map(config: Config, *, opens: Collection[str] = DEVICE_KINDS) -> PlaceMap | None:
    """``map.path``, else the sim world's map where ``opens`` includes a sim device, else None.
    A bad map or world file is an :class:`~huskyloc.errors.InputError` naming it (exit 2)."""
    if config.map.path:
        return PlaceMap(OccupancyMap.load(config.map.path), Path(config.map.path).stem, str(config.map.path))
    if not uses_sim_world(config, opens):
        return None
    from drivers.sim.geometry import build_solids
    from drivers.sim.mapgen import FREE_THRESH, OCCUPIED_THRESH, rasterise
    from huskyloc.simworld import load_world_spec

    spec = load_world_spec(config)
    raster = rasterise(spec, build_solids(spec))
    source = f"sim world {spec.name}"
    occupancy = OccupancyMap.from_pixels(raster.pixels, raster.resolution_m, (*raster.origin_xy, 0.0),
                                         occupied_thresh=OCCUPIED_THRESH, free_thresh=FREE_THRESH, source=source)
    return PlaceMap(occupancy, spec.name, source)
