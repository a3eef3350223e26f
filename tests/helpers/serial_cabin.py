"""The simulated cabin behind the fake A200 MCU and the fake Marvelmind on ptys (what
``huskyloc sim devices`` runs), for nav tests through the real serial drivers."""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from drivers.sim.geometry import build_solids
from drivers.sim.mapgen import rasterise, write_map
from drivers.sim.world import SimWorld
from huskyloc.config import load_config
from huskyloc.occupancy import OccupancyMap
from huskyloc.simworld import open_sim_world

__all__ = ["serial_cabin"]


@contextmanager
def serial_cabin(tmp_path: Path, sim_sets: Sequence[str] = ()) -> Iterator[tuple[list[str], SimWorld, float,
                                                                                OccupancyMap]]:
    """The cabin behind the fake A200 and Marvelmind on ptys: nav's ``--set`` items, the world,
    its clock offset to the drivers' and its (true) map. ``sim_sets`` (e.g. ``sim.start=[...]``)
    configure the world and are among the items."""
    from drivers.sim.ptys import SimSerialDevices

    sim_config = load_config(None, ["sim.world=cabin", *sim_sets])
    world = open_sim_world(sim_config, realtime_factor=1.0)
    try:
        sim = sim_config.sim
        fakes = SimSerialDevices(world, beacon_noise_m=sim.beacon_noise_m, beacon_rate_hz=sim.beacon_rate_hz,
                                 heading_noise_deg=sim.heading_noise_deg, link_dir=tmp_path / "dev")
        try:
            map_path = write_map(rasterise(world.spec, build_solids(world.spec)), tmp_path / "map", "cabin")
            sets = ["sim.world=cabin", *sim_sets, "base.backend=a200", f"base.a200.url={fakes.husky_path}",
                    "beacon.backend=marvelmind", f"beacon.url={fakes.marvelmind_path}", f"map.path={map_path}",
                    "camera.backend=replay"]
            yield sets, world, time.monotonic() - world.clock.monotonic(), OccupancyMap.load(map_path)
        finally:
            fakes.close()
    finally:
        world.close()
