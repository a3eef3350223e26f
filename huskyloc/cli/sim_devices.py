"""``huskyloc sim devices``: the fake A200 MCU and the fake Marvelmind on pseudo-terminals,
driven by the simulated robot, until SIGINT or SIGTERM.

Prints one ``NAME PATH`` line per device on stdout (``husky-a200``, ``marvelmind``), then the
``--set`` overrides that point a second huskyloc at them on stderr. With ``--link-dir DIR`` it
also publishes the robot's true pose on the Unix datagram socket ``DIR/pose``
(:mod:`drivers.sim.pose_link`, printed as ``pose PATH``), which a sim camera in the other
process follows (``camera.sim_follow``). The world runs in real time
(``sim.realtime_factor`` other than 1, including the default 0, is taken as 1 with a
warning, since the drivers on the other end use the wall clock). ``--view [HOST:]PORT`` serves
the simulated robot's true pose and the world's map live (docs/view.md).

A device thread (physics ticker, fake MCU, fake Marvelmind) that dies of an exception ends the
command with exit status 1: a process that lives on without its beacon or its physics would
look healthy to whoever started it.
"""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import Any

import structlog

from huskyloc.config import Config

__all__ = ["run_sim_devices"]

log = structlog.get_logger(__name__)

STATUS_PERIOD_S = 10.0


def run_sim_devices(config: Config, *, world: str | None = None, seed: int | None = None,
                    link_dir: str | None = None, stop: threading.Event | None = None) -> int:
    from drivers.sim.pose_link import POSE_LINK_NAME, PosePublisher
    from drivers.sim.ptys import SimSerialDevices
    from huskyloc.simworld import open_sim_world
    from huskyloc.view.hooks import start_sim_view

    factor = config.sim.realtime_factor
    if factor != 1.0:  # 0 (stepped) or any other pace would run away from the wall clock
        log.warning("sim.devices_realtime", realtime_factor=factor, using=1.0,
                    reason="serial drivers on the other end run on the wall clock")
        factor = 1.0
    done = stop if stop is not None else threading.Event()
    previous = _install_handlers(done) if stop is None else {}
    died: list[str] = []
    previous_hook = threading.excepthook

    def on_thread_death(hook_args: threading.ExceptHookArgs) -> None:
        name = hook_args.thread.name if hook_args.thread is not None else "?"
        log.error("sim.device_thread_died", thread=name, error=repr(hook_args.exc_value),
                  exc_info=(hook_args.exc_type, hook_args.exc_value, hook_args.exc_traceback))
        died.append(name)
        done.set()

    threading.excepthook = on_thread_death
    try:
        with open_sim_world(config, world, realtime_factor=factor, seed=seed) as sim:
            address = config.beacon.address if config.beacon.address is not None else 5
            with SimSerialDevices(sim, link_dir=Path(link_dir) if link_dir else None, beacon_address=address,
                                  beacon_noise_m=config.sim.beacon_noise_m, beacon_rate_hz=config.sim.beacon_rate_hz,
                                  heading_noise_deg=config.sim.heading_noise_deg,
                                  beacon_mount_offset_m=config.pose.beacon_offset_m,
                                  map_from_beacon=config.pose.map_from_beacon,
                                  seed=sim.options.seed) as devices:
                publisher = PosePublisher(sim, Path(link_dir) / POSE_LINK_NAME) if link_dir else None
                view = start_sim_view(config, sim)  # --view: the true pose live (docs/view.md)
                try:
                    print(f"husky-a200 {devices.husky_path}", flush=True)  # noqa: T201 - data on stdout
                    print(f"marvelmind {devices.marvelmind_path}", flush=True)  # noqa: T201
                    follow = ""
                    if publisher is not None:
                        print(f"pose {publisher.path}", flush=True)  # noqa: T201
                        follow = f" --set camera.backend=sim --set camera.sim_follow={publisher.path}"
                    print("point huskyloc at them with: --set base.backend=a200"  # noqa: T201
                          f" --set base.a200.url={devices.husky_path}"
                          f" --set beacon.backend=marvelmind --set beacon.url={devices.marvelmind_path}{follow}",
                          file=sys.stderr, flush=True)
                    while not done.wait(STATUS_PERIOD_S):  # real time: this loop only reports
                        pose = sim.ground_truth()
                        log.info("sim.pose", x_m=round(pose.x_m, 3), y_m=round(pose.y_m, 3),
                                 yaw_rad=round(pose.yaw_rad, 3), collisions=sim.robot.collisions,
                                 pose_link_sent=None if publisher is None else publisher.sent)
                finally:
                    view.close()
                    if publisher is not None:
                        publisher.close()
    finally:
        threading.excepthook = previous_hook
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    if died:
        log.error("sim.devices_failed", threads=died, hint="a device thread died; the devices are gone")
        return 1
    return 0


def _install_handlers(done: threading.Event) -> dict[int, Any]:
    def handler(signum: int, frame: FrameType | None) -> None:
        log.info("sim.devices_stopping", signal=signal.Signals(signum).name)
        done.set()

    previous: dict[int, Any] = {}
    for signum in (signal.SIGINT, signal.SIGTERM):
        previous[signum] = signal.getsignal(signum)
        signal.signal(signum, handler)
    return previous
