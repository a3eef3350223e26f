"""One simulated world: the room, the robot in it, the sim clock and the renderer. The sim
devices (:mod:`drivers.sim.devices`) are views onto one :class:`SimWorld`.

The physics advances with the clock: in stepped mode (``realtime_factor`` 0) the clock's
advance hook steps it tick by tick whenever someone sleeps; in real-time mode a ticker thread
(and every device query, through :meth:`SimWorld.sync`) catches it up with the clock. Each
physics step reads the attached base's :meth:`~drivers.contracts.Base.current_command`, so
the command timeout and the e-stop latch apply in sim time.

Randomness comes from ``numpy`` generators seeded with ``(seed, stream)``: the odometry and
each device draw from their own stream, so one seed reproduces a run.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import structlog

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.geometry import Pose2D, interpolate_pose, wrap_angle
from drivers.sim.clock import SimClock
from drivers.sim.geometry import CollisionChecker, Solid, build_solids
from drivers.sim.mapgen import GridMap, rasterise, write_map
from drivers.sim.robot import Kinematics, SimRobot
from drivers.sim.spec import WorldError, WorldSpec, load_world
from drivers.timeseries import TimeSeries
from drivers.types import ZERO_COMMAND, VelocityCommand

if TYPE_CHECKING:
    from drivers.sim.render import Lighting, SceneRenderer

__all__ = ["RNG_STREAMS", "SimWorld", "WorldOptions", "open_world"]

log = structlog.get_logger(__name__)

#: seed streams: ``np.random.default_rng((seed, stream))``
RNG_STREAMS = {"odometry": 1, "beacon": 2, "camera": 3, "sample": 4}
MAP_RESOLUTION_M = 0.05

StepListener = Callable[[float], None]
CommandSource = Callable[[], VelocityCommand]


@dataclass(frozen=True)
class WorldOptions:
    realtime_factor: float = 1.0
    seed: int = 0
    gl_backend: str = "auto"
    physics_hz: float = 100.0
    kinematics: Kinematics = field(default_factory=Kinematics)
    #: (x_m, y_m, yaw_rad); None: the world file's ``robot.start``
    start: tuple[float, float, float] | None = None
    history_s: float = 10.0
    #: the wall clock that real-time sim time follows (tests script it to jump, as after SIGSTOP)
    wall_clock: Clock = SYSTEM_CLOCK


class SimWorld:
    """The shared state behind the sim devices. Use :func:`open_world`."""

    def __init__(self, spec: WorldSpec, options: WorldOptions = WorldOptions()):
        self.spec = spec
        self.options = options
        self.solids: tuple[Solid, ...] = tuple(build_solids(spec))
        self.checker = CollisionChecker(spec, list(self.solids))
        self.dt_s = 1.0 / options.physics_hz
        self.clock = SimClock(options.realtime_factor, tick_s=self.dt_s, wall=options.wall_clock)
        x, y, yaw = options.start if options.start is not None else (
            spec.robot.start[0], spec.robot.start[1], math.radians(spec.robot.start[2]))
        hits = self.checker.hits(x, y, yaw)
        if hits:
            raise WorldError(spec.source, "robot.start", f"start pose ({x:.2f}, {y:.2f}) collides with {hits}")
        self.robot = SimRobot(self.checker, Pose2D(x, y, wrap_angle(yaw), self.clock.monotonic()),
                              options.kinematics, self.rng("odometry"))
        self._lock = threading.RLock()
        self._stepping = False  # inside _physics_to (only the thread holding _lock can see True)
        self._steps = 0
        self._t0_s = self.clock.monotonic()
        # every physics step's true pose, the last history_s of steps (by count, as the steps are
        # regular); pose_at clamps to it (hold without limit) and the steps have no gaps to refuse
        self._history: TimeSeries[Pose2D] = TimeSeries(
            interpolate_pose, max_gap_s=math.inf, hold_s=math.inf, history_s=None,
            max_len=max(2, int(options.history_s * options.physics_hz)))
        self._record_pose()
        self._command_source: CommandSource | None = None
        self._step_listeners: list[StepListener] = []
        self._collision_listeners: list[Callable[[list[str]], None]] = []
        self._renderer: SceneRenderer | None = None
        self._grid: GridMap | None = None
        self._closed = False
        self.clock.add_advance_hook(self._physics_to)
        self._stop = threading.Event()
        self._ticker: threading.Thread | None = None
        if not self.clock.stepped:
            self._ticker = threading.Thread(target=self._tick, name="sim-physics", daemon=True)
            self._ticker.start()
        log.info("sim.world_opened", world=spec.name, realtime_factor=options.realtime_factor,
                 seed=options.seed, solids=len(self.solids))

    # -- randomness, devices ------------------------------------------------------------------
    def rng(self, stream: str) -> np.random.Generator:
        return np.random.default_rng((self.options.seed, RNG_STREAMS[stream]))

    def attach_command_source(self, source: CommandSource | None) -> None:
        """The physics reads ``source()`` every step (the sim base's ``current_command``)."""
        with self._lock:
            self._command_source = source

    def add_step_listener(self, listener: StepListener) -> None:
        with self._lock:
            self._step_listeners.append(listener)

    def remove_step_listener(self, listener: StepListener) -> None:
        with self._lock:
            if listener in self._step_listeners:
                self._step_listeners.remove(listener)

    def add_collision_listener(self, listener: Callable[[list[str]], None]) -> None:
        with self._lock:
            self._collision_listeners.append(listener)

    def remove_collision_listener(self, listener: Callable[[list[str]], None]) -> None:
        with self._lock:
            if listener in self._collision_listeners:
                self._collision_listeners.remove(listener)

    # -- physics ------------------------------------------------------------------------------
    def _physics_to(self, t_s: float) -> None:
        with self._lock:
            if self._stepping:
                # re-entered on the stepping thread (the lock is an RLock): a listener asked for
                # the pose (pose_at -> sync) while a step is being delivered. The outer loop is
                # already catching up; stepping here too recursed once per step behind, which
                # after a stall of a few seconds (SIGSTOP, a loaded host) was a RecursionError
                # that killed the physics or fake-beacon thread.
                return
            self._stepping = True
            try:
                self._step_until(t_s)
            finally:
                self._stepping = False

    def _step_until(self, t_s: float) -> None:
        """The physics steps up to ``t_s`` (lock held, not re-entered)."""
        while self._t0_s + (self._steps + 1) * self.dt_s <= t_s + 1e-9:
            self._steps += 1
            t_step = self._t0_s + self._steps * self.dt_s
            source = self._command_source
            command = source() if source is not None else ZERO_COMMAND
            if self.robot.step(self.dt_s, command):
                log.warning("sim.collision", hits=self.robot.last_hits, x_m=round(self.robot.pose.x_m, 3),
                            y_m=round(self.robot.pose.y_m, 3))
                for on_collision in list(self._collision_listeners):
                    on_collision(list(self.robot.last_hits))
            self._record_pose()
            for listener in list(self._step_listeners):
                listener(t_step)

    def sync(self) -> None:
        """Bring the physics up to the clock (a no-op in stepped mode, where it always is)."""
        if not self.clock.stepped and not self._closed:
            self._physics_to(self.clock.monotonic())

    def _tick(self) -> None:
        period_s = min(0.02, max(0.001, self.dt_s / self.clock.realtime_factor))
        while not self._stop.wait(period_s):
            self.sync()

    @property
    def physics_time_s(self) -> float:
        return self._t0_s + self._steps * self.dt_s

    # -- ground truth -------------------------------------------------------------------------
    def ground_truth(self) -> Pose2D:
        """The robot's true pose now (``t_mono_s`` on the sim clock)."""
        self.sync()
        with self._lock:
            return self.robot.pose

    def pose_at(self, t_s: float) -> Pose2D:
        """The true pose at sim time ``t_s``, interpolated between physics steps (yaw the short
        way round), stamped with its time; clamped to the kept history (``history_s``): before
        or after it, the oldest or the newest step's pose, stamped with that step's time."""
        self.sync()
        with self._lock:
            found = self._history.at(t_s)
        # never None: the history always holds the current pose, has no holes, and neither a
        # gap nor a hold limit
        assert found is not None
        return found[0]

    def _record_pose(self) -> None:
        """Add the robot's pose now to the history (lock held or not shared yet)."""
        self._history.add(self.robot.pose.t_mono_s, self.robot.pose)

    def set_pose(self, x_m: float, y_m: float, yaw_rad: float) -> None:
        """Teleport the robot (tests, tools). Raises ValueError if the footprint collides there."""
        hits = self.checker.hits(x_m, y_m, yaw_rad)
        if hits:
            raise ValueError(f"pose ({x_m:.2f}, {y_m:.2f}, {yaw_rad:.2f}) collides with {hits}")
        with self._lock:
            self.robot.teleport(Pose2D(x_m, y_m, wrap_angle(yaw_rad), self.physics_time_s))
            self._history.clear()
            self._record_pose()

    # -- map and sampling ---------------------------------------------------------------------
    def occupancy(self, resolution_m: float = MAP_RESOLUTION_M) -> GridMap:
        if resolution_m != MAP_RESOLUTION_M:
            return rasterise(self.spec, self.solids, resolution_m=resolution_m)
        if self._grid is None:
            self._grid = rasterise(self.spec, self.solids, resolution_m=resolution_m)
        return self._grid

    def write_map(self, out_dir: str | Path, resolution_m: float = MAP_RESOLUTION_M) -> Path:
        """Write ``<world>.pgm`` + ``<world>.yaml`` (map_server) into ``out_dir``."""
        return write_map(self.occupancy(resolution_m), out_dir, self.spec.name)

    def cell_free(self, x_m: float, y_m: float) -> bool:
        grid = self.occupancy()
        ox, oy = grid.origin_xy
        col = math.floor((x_m - ox) / grid.resolution_m)
        row = grid.pixels.shape[0] - 1 - math.floor((y_m - oy) / grid.resolution_m)
        if not (0 <= row < grid.pixels.shape[0] and 0 <= col < grid.pixels.shape[1]):
            return False
        return bool(grid.pixels[row, col] == 254)

    def pose_free(self, x_m: float, y_m: float, yaw_rad: float) -> bool:
        """The footprint touches nothing and the centre lies in a free map cell."""
        return self.cell_free(x_m, y_m) and not self.checker.collides(x_m, y_m, yaw_rad)

    def sample_free_poses(self, rng: np.random.Generator, count: int,
                          max_tries: int = 1000) -> npt.NDArray[np.float64]:
        """``count`` poses (N, 3: x, y, yaw) uniform over the collision-free space."""
        x0, y0, x1, y1 = self.spec.bounds()
        out: list[tuple[float, float, float]] = []
        tries = 0
        while len(out) < count:
            batch = max(64, 2 * (count - len(out)))
            xs = rng.uniform(x0, x1, batch)
            ys = rng.uniform(y0, y1, batch)
            yaws = rng.uniform(-math.pi, math.pi, batch)
            for x, y, yaw in zip(xs, ys, yaws, strict=True):
                if len(out) < count and self.pose_free(float(x), float(y), float(yaw)):
                    out.append((float(x), float(y), float(yaw)))
            tries += 1
            if tries > max_tries and not out:
                raise WorldError(self.spec.source, "", "no collision-free pose found for the robot footprint")
        return np.array(out, dtype=np.float64).reshape(-1, 3)

    # -- rendering ----------------------------------------------------------------------------
    @property
    def renderer(self) -> SceneRenderer:
        if self._renderer is None:
            from drivers.sim.mjcf import build_scene
            from drivers.sim.render import SceneRenderer

            self._renderer = SceneRenderer(build_scene(self.spec), self.spec.camera,
                                           gl_backend=self.options.gl_backend)
        return self._renderer

    def render(self, x_m: float, y_m: float, yaw_rad: float, *, width: int | None = None,
               height: int | None = None, lighting: Lighting | None = None) -> npt.NDArray[np.uint8]:
        """The camera image (BGR) with the base at a pose (``lighting``: see :mod:`drivers.sim.render`)."""
        return self.renderer.render(x_m, y_m, yaw_rad, width=width, height=height, lighting=lighting)

    # -- lifecycle ------------------------------------------------------------------------------
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join(timeout=2.0)
        if self._renderer is not None:
            self._renderer.close()
        log.info("sim.world_closed", world=self.spec.name, sim_time_s=round(self.physics_time_s, 3),
                 collisions=self.robot.collisions)

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def open_world(world: str | Path | WorldSpec, options: WorldOptions = WorldOptions()) -> SimWorld:
    """Load a world file (or take a parsed spec) and start its simulation."""
    spec = world if isinstance(world, WorldSpec) else load_world(world)
    return SimWorld(spec, options)
