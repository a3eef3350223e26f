"""What moves the robot during capture: the walker (``random-walk``) or the operator
(``teleop``). Both give a command per frame; the daemon applies the safety rules around it,
and asks the mode, through the hooks of :class:`Motion`, where the two differ: whether it has
latched a stop itself, whether a collision latch may be released for it to back off, and
whether an e-stop ends the run or waits for the operator."""

from __future__ import annotations

from abc import ABC, abstractmethod

import structlog

from drivers.contracts import Base
from drivers.geometry import Pose2D
from drivers.types import ZERO_COMMAND, BaseStatus, VelocityCommand
from huskyloc.capture.walker import RandomWalker
from huskyloc.teleop.control import TeleopController
from huskyloc.teleop.inputs import TeleopInput

__all__ = ["Motion", "TeleopMotion", "WalkMotion"]

log = structlog.get_logger(__name__)


class Motion(ABC):
    """One command per control cycle; ``pose`` is fresh (the daemon stops on a stale one)."""

    #: the ``--mode`` name
    name: str
    #: for messages ("random walk stopped: ...")
    label: str

    @abstractmethod
    def command(self, pose: Pose2D, now_s: float, status: BaseStatus) -> VelocityCommand: ...

    @abstractmethod
    def state(self) -> str:
        """A word or two for the status line."""

    @abstractmethod
    def close(self) -> None:
        """Release what the mode holds (input devices)."""

    def latched_stop(self) -> str | None:
        """Why the mode has stopped itself for good (the daemon latches the e-stop with it and
        ends the run as a safety stop), else None."""
        return None

    def backs_off_collisions(self) -> bool:
        """Whether the daemon may release a collision's e-stop latch for this mode to back
        away from it (the walk, a bounded number of times); else a collision stays latched."""
        return False

    def on_estop(self, pose: Pose2D | None, now_s: float, status: BaseStatus) -> bool:
        """Each cycle the base is e-stopped (and zeroed): True while the mode can end the e-stop
        itself (teleop: the operator's release button, read here), False when an e-stop ends
        the run (the walk). ``pose`` is the latest, or None."""
        return False

    @property
    def collisions(self) -> int:
        """Collisions the mode reacted to (the summary's ``collisions``)."""
        return 0


class WalkMotion(Motion):
    """The random / coverage walk. A collision — reported by the base, or a contact the
    daemon's :class:`~huskyloc.safety.ContactDetector` found, which the daemon folds into
    ``status.collision`` — is passed to the walker on its rising edge (the flag stays up while
    in contact)."""

    name = "random-walk"
    label = "random walk"

    def __init__(self, walker: RandomWalker):
        self.walker = walker
        self._was_colliding = False

    def command(self, pose: Pose2D, now_s: float, status: BaseStatus) -> VelocityCommand:
        collision = status.collision and not self._was_colliding
        self._was_colliding = status.collision
        return self.walker.step(pose, now_s, collision=collision)

    def state(self) -> str:
        return str(self.walker.state)

    def latched_stop(self) -> str | None:
        return "repeated collisions" if self.walker.collision_latched else None

    def backs_off_collisions(self) -> bool:
        return not self.walker.collision_latched

    @property
    def collisions(self) -> int:
        return self.walker.collisions

    def close(self) -> None:
        pass


class TeleopMotion(Motion):
    """The operator's command while the dead-man is held. A collision (reported by the base
    or found by the daemon's contact detector: a stick held into a wall) latches the base's
    e-stop; the operator's release button/key releases it once the hardware no longer
    reports an e-stop (motion then needs a new command, DESIGN.md §8.3)."""

    name = "teleop"
    label = "teleop"

    def __init__(self, source: TeleopInput, controller: TeleopController, base: Base):
        self.source = source
        self.controller = controller
        self.base = base
        self._was_release = False
        self._was_colliding = False
        self._state = "released"

    def command(self, pose: Pose2D, now_s: float, status: BaseStatus) -> VelocityCommand:
        teleop = self.source.state()
        if status.collision and not self._was_colliding:
            self.base.request_estop("collision")
        self._was_colliding = status.collision
        release_edge = teleop.release and not self._was_release
        self._was_release = teleop.release
        if release_edge and self.base.estop_latched:
            if status.estop:
                log.warning("teleop.release_refused", reason="the base still reports an e-stop")
            else:
                self.base.release_estop()
        if not teleop.connected:
            self._state = "gamepad lost"
            return ZERO_COMMAND
        held = self.controller.held(teleop, now_s)
        self._state = ("turbo" if teleop.turbo else "driving") if held else "released"
        return self.controller.command(teleop, now_s)

    def state(self) -> str:
        return self._state

    def on_estop(self, pose: Pose2D | None, now_s: float, status: BaseStatus) -> bool:
        if pose is not None:  # the command itself is dropped: the base is zeroed while e-stopped
            self.command(pose, now_s, status)
        return True

    def close(self) -> None:
        self.source.close()
