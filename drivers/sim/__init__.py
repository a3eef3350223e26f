"""The simulated world (MuJoCo) behind the ``sim`` backends of all three device kinds.

``world = open_world("config/worlds/cabin.yaml", WorldOptions(realtime_factor=0, seed=1))``;
then :class:`~drivers.sim.devices.SimBase`, :class:`~drivers.sim.devices.SimBeacon` and
:class:`~drivers.sim.devices.SimCamera` over it. Importing this package does not import MuJoCo
(that happens on the first render, after the OpenGL backend is chosen: :mod:`drivers.sim.gl`).
"""

from drivers.geometry import Pose2D
from drivers.sim.clock import SimClock
from drivers.sim.robot import Kinematics
from drivers.sim.spec import WorldError, WorldSpec, load_world
from drivers.sim.world import SimWorld, WorldOptions, open_world

__all__ = [
    "Kinematics",
    "Pose2D",
    "SimClock",
    "SimWorld",
    "WorldError",
    "WorldOptions",
    "WorldSpec",
    "load_world",
    "open_world",
]
