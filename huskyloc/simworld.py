"""Config -> simulated world: where a world name points and which options the config gives.

A world is named by ``sim.world`` (or ``--world``): a bare name is looked up as
``<config dir>/worlds/NAME.yaml``; anything with a slash or a ``.yaml`` suffix is a path
(relative to the current directory, else to the config directory). Importing this module does
not import MuJoCo.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from huskyloc.config import Config
from huskyloc.errors import ConfigError

if TYPE_CHECKING:
    from drivers.sim.spec import WorldSpec
    from drivers.sim.world import SimWorld, WorldOptions

__all__ = ["load_world_spec", "open_sim_world", "world_options", "world_path"]


def world_path(config: Config, world: str | None = None, *, key: str = "sim.world") -> Path:
    """The world file for ``world`` (default ``config.sim.world``); ConfigError if missing."""
    name = world if world is not None else config.sim.world
    source = config.source or "<defaults>" if world is None else f"--world {name}"
    if "/" in name or name.endswith((".yaml", ".yml")):
        candidates = [Path(name), config.config_dir / name]
    else:
        candidates = [config.config_dir / "worlds" / f"{name}.yaml"]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    known = sorted(p.stem for p in (config.config_dir / "worlds").glob("*.yaml"))
    raise ConfigError(source, key, f"no world file {candidates[0]} (known worlds: {', '.join(known) or 'none'})")


@contextmanager
def _world_errors() -> Iterator[None]:
    """A world file's WorldError as the ConfigError (exit 2) that names the file and key."""
    from drivers.sim.spec import WorldError

    try:
        yield
    except WorldError as exc:
        raise ConfigError(exc.source, exc.key_path, exc.message) from exc


def load_world_spec(config: Config, world: str | None = None) -> WorldSpec:
    """The world file alone (no MuJoCo), for checks before anything opens."""
    from drivers.sim.spec import load_world

    path = world_path(config, world)
    with _world_errors():
        return load_world(path)


def world_options(config: Config, *, realtime_factor: float | None = None, seed: int | None = None) -> WorldOptions:
    from drivers.sim.robot import Kinematics
    from drivers.sim.world import WorldOptions

    sim, base = config.sim, config.base
    kinematics = Kinematics(
        max_linear_mps=base.max_linear_mps, max_angular_radps=base.max_angular_radps,
        max_linear_accel_mps2=sim.max_linear_accel_mps2, max_angular_accel_radps2=sim.max_angular_accel_radps2,
        track_width_m=base.a200.track_width_m * base.a200.skid_multiplier, odometry_noise=sim.odometry_noise,
        wheel_slip=sim.wheel_slip)
    start = None if sim.start is None else (sim.start[0], sim.start[1], math.radians(sim.start[2]))
    return WorldOptions(
        realtime_factor=sim.realtime_factor if realtime_factor is None else realtime_factor,
        seed=sim.seed if seed is None else seed, gl_backend=sim.gl_backend, physics_hz=sim.physics_hz,
        kinematics=kinematics, start=start)


def open_sim_world(config: Config, world: str | None = None, *, realtime_factor: float | None = None,
                   seed: int | None = None) -> SimWorld:
    """Open the configured world; world-file errors become ConfigError naming the file and key."""
    from drivers.sim.world import open_world

    spec = load_world_spec(config, world)
    with _world_errors():  # the start pose is checked against the world's solids only here
        return open_world(spec, world_options(config, realtime_factor=realtime_factor, seed=seed))
