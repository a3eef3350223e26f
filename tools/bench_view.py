#!/usr/bin/env python3
"""Does the view cost the control loop anything? The nav loop's tick period and capture's
trigger → durable latency, in the simulator in real time (``sim.realtime_factor`` 1), each in
four runs in one process (same seed, same route), and the ratio of each run to the first:

- ``view off``: ``view.record`` false, no server (the baseline);
- ``recording``: ``run.mcap`` / ``session-N.mcap`` written (the default);
- ``+ client``: recording and the live server with a client in another process that
  subscribes to every channel and decodes what it gets;
- ``+ stalled client``: a client that subscribes and then never reads (the SDK's per-client
  backlog fills and drops); ``rss +MB`` shows the process's memory growth over the run.

nav: ``nav.pose_source`` beacon on a two-waypoint route in the apartment (the tick period is
``route.csv``'s ``t_mono_s`` spacing; the target is 1 / ``nav.control_hz``). capture: random
walk in the cabin with a 30 fps camera (``durable`` is trigger → row fsynced, from the
capture's own stats). Both daemons publish camera frames only where they read them (capture).

Also ``publisher memory``: the publisher alone, flooded, with no client, a reading one and a
stalled one (RSS start / peak / end: a stalled client must not grow it without bound).

``python tools/bench_view.py [--nav-seconds 40] [--capture-seconds 20] [--memory-seconds 20]``
``[--only nav|capture|memory]``
"""

from __future__ import annotations

import argparse
import csv
import itertools
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("MUJOCO_GL", "egl")

ROUTE = """frame: map
mode: loop
loops: 50
waypoints:
  - {x_m: 6.2, y_m: 3.4, name: living}
  - {x_m: 4.1, y_m: 4.4, name: centre}
"""

CLIENT = """
import sys, time
from huskyloc.view.readback import collect_live
deadline = time.monotonic() + 60.0
while True:  # until the server is up
    try:
        s = collect_live(sys.argv[1], timeout_s=float(sys.argv[2]), read_for_s=float(sys.argv[2]),
                         stall=sys.argv[3] == "1")
        break
    except OSError:
        if time.monotonic() > deadline:
            raise
        time.sleep(0.2)
print(s.received, len(s.channels), flush=True)
"""

RUNS = (("view off", False, None), ("recording", True, None), ("+ client", True, "read"),
        ("+ stalled client", True, "stall"))


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


class Client:
    """The live client in its own process (its decoding must not share our GIL); it retries
    until the server is up."""

    def __init__(self, port: int, seconds: float, mode: str):
        self.port, self.seconds, self.mode = port, seconds, mode
        self.result = ""
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        out = subprocess.run([sys.executable, "-c", CLIENT, f"ws://127.0.0.1:{self.port}", str(self.seconds),
                              "1" if self.mode == "stall" else "0"], cwd=REPO, capture_output=True, text=True,
                             check=False)
        self.result = out.stdout.strip() or out.stderr.strip()[-200:]

    def join(self) -> str:
        self._thread.join(self.seconds + 90.0)
        return self.result


def view_overrides(record: bool, client: str | None, port: int) -> list[str]:
    items = [f"view.record={'true' if record else 'false'}"]
    if client is not None:
        items += ["view.enabled=true", "view.host=127.0.0.1", f"view.port={port}"]
    return items


def nav_run(seconds: float, record: bool, client: str | None, work: Path) -> dict[str, Any]:
    from huskyloc.config import load_config
    from huskyloc.metrics import percentile
    from huskyloc.nav.daemon import run_nav

    route = work / "route.yaml"
    route.write_text(ROUTE)
    port = free_port()
    config = load_config(REPO / "config" / "sim-apartment.yaml", [
        "sim.realtime_factor=1", "nav.pose_source=beacon", *view_overrides(record, client, port)])
    report = work / f"nav-{len(list(work.iterdir()))}"
    watcher = Client(port, seconds, client) if client else None
    stop = threading.Timer(seconds, lambda: os.kill(os.getpid(), 15))
    rss0 = rss_mb()
    stop.start()
    try:
        run_nav(config, waypoints=str(route), report_dir=str(report), handle_signals=True)
    finally:
        stop.cancel()
    rss1 = rss_mb()
    with (report / "route.csv").open() as handle:
        times = [float(row["t_mono_s"]) for row in csv.DictReader(handle)]
    periods = [b - a for a, b in itertools.pairwise(times)]
    return {"ticks": len(times), "p50_ms": 1000 * percentile(periods, 50.0), "p99_ms": 1000 * percentile(periods, 99.0),
            "rss_mb": rss1 - rss0, "client": watcher.join() if watcher else "",
            "mcap_kb": (report / "run.mcap").stat().st_size / 1024 if (report / "run.mcap").exists() else 0.0}


def capture_run(seconds: float, record: bool, client: str | None, work: Path) -> dict[str, Any]:
    from huskyloc.capture.daemon import CaptureLimits
    from huskyloc.capture.session import capture_session
    from huskyloc.config import load_config
    from huskyloc.devices import open_devices
    from huskyloc.metrics import percentile

    port = free_port()
    config = load_config(REPO / "config" / "huskyloc.yaml", [
        "sim.realtime_factor=1", "camera.width=320", "camera.height=240", "camera.fps=30", "capture.fsync=true",
        "capture.seed=11", *view_overrides(record, client, port)])
    out = work / f"capture-{len(list(work.iterdir()))}"
    watcher = Client(port, seconds, client) if client else None
    rss0 = rss_mb()
    with open_devices(config) as devices, capture_session(config, devices, mode="random-walk", out_dir=out,
                                                          limits=CaptureLimits(duration_s=seconds)) as daemon:
        stats = daemon.run()
    rss1 = rss_mb()
    mcaps = list(out.glob("*.mcap")) + list(out.parent.glob(f"{out.name}*.mcap"))
    return {"samples": stats.samples, "p50_ms": 1000 * percentile(stats.latencies_s, 50.0),
            "p99_ms": 1000 * percentile(stats.latencies_s, 99.0), "rss_mb": rss1 - rss0,
            "client": watcher.join() if watcher else "",
            "mcap_kb": sum(p.stat().st_size for p in mcaps) / 1024}


def memory_run(seconds: float, client: str | None) -> dict[str, Any]:
    """The publisher alone, flooded (640x480 frames at 30 Hz, all published; poses and status
    at 100 Hz) with no client, a reading client or a stalled one: the process's RSS over the run."""
    import numpy as np

    from huskyloc.view.publisher import ViewPublisher
    from huskyloc.view.settings import ViewSettings

    port = free_port()
    watcher = Client(port, seconds, client) if client else None
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)  # noise: JPEGs of ~200 kB, the worst case
    rss = [rss_mb()]
    with ViewPublisher(ViewSettings(enabled=True, port=port, record=False, camera_max_hz=30.0), verb="bench") as pub:
        t0 = time.monotonic()
        next_rss = t0 + 1.0
        i = 0
        while time.monotonic() - t0 < seconds:
            now = time.monotonic()
            for kind in ("belief", "truth", "odometry"):
                pub.pose(kind, 0.001 * i, 0.0, 0.0, now)
            pub.status(now, state="drive", waypoint=0, distance_m=1.0)
            if i % 3 == 0:
                pub.camera(frame, now)
            if now >= next_rss:
                rss.append(rss_mb())
                next_rss += 1.0
            i += 1
            time.sleep(0.01)
        stats = dict(pub.stats)
    return {"rss_start_mb": rss[0], "rss_peak_mb": max(rss), "rss_end_mb": rss[-1], "stats": stats,
            "client": watcher.join() if watcher else ""}


def table(title: str, rows: list[tuple[str, dict[str, Any]]], count_key: str) -> None:
    base = rows[0][1]
    print(f"\n{title}")
    print(f"{'run':18} {count_key:>7} {'p50 ms':>8} {'p99 ms':>8} {'p50 x':>6} {'p99 x':>6} {'rss +MB':>8} "
          f"{'mcap kB':>8}  client (messages, channels)")
    for name, r in rows:
        print(f"{name:18} {r[count_key]:7d} {r['p50_ms']:8.2f} {r['p99_ms']:8.2f} {r['p50_ms'] / base['p50_ms']:6.2f} "
              f"{r['p99_ms'] / base['p99_ms']:6.2f} {r['rss_mb']:8.1f} {r['mcap_kb']:8.0f}  {r['client']}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--nav-seconds", type=float, default=40.0)
    parser.add_argument("--capture-seconds", type=float, default=20.0)
    parser.add_argument("--memory-seconds", type=float, default=20.0)
    parser.add_argument("--only", choices=("nav", "capture", "memory"))
    args = parser.parse_args(argv)
    from huskyloc.config import Config
    from huskyloc.logging import configure_logging

    configure_logging("warning")
    if args.only in (None, "memory"):
        print(f"\npublisher memory, flooded for {args.memory_seconds:g} s (640x480 noise frames at 30 Hz, "
              "poses + status at 100 Hz)")
        print(f"{'client':10} {'rss start':>9} {'peak':>7} {'end':>7}  dropped  client (messages, channels)")
        for name in (None, "read", "stall"):
            r = memory_run(args.memory_seconds, name)
            dropped = r["stats"]["dropped_queue_full"] + r["stats"]["dropped_frames_in_flight"]
            print(f"{name or 'none':10} {r['rss_start_mb']:9.1f} {r['rss_peak_mb']:7.1f} {r['rss_end_mb']:7.1f}  "
                  f"{dropped:7d}  {r['client']}")
        if args.only == "memory":
            return 0

    if not hasattr(Config(), "view"):
        print("bench_view: this tree has no `view` config section (the daemons are not wired to the view)",
              file=sys.stderr)
        return 1
    with tempfile.TemporaryDirectory(prefix="bench-view-") as tmp:
        work = Path(tmp)
        if args.only != "capture":
            nav = [(name, nav_run(args.nav_seconds, record, client, work)) for name, record, client in RUNS]
            table(f"nav loop period, {args.nav_seconds:g} s each (apartment, beacon, 20 Hz target)", nav, "ticks")
        if args.only != "nav":
            cap = [(name, capture_run(args.capture_seconds, record, client, work)) for name, record, client in RUNS]
            table(f"capture trigger -> durable, {args.capture_seconds:g} s each (cabin, 30 fps, fsync on)", cap,
                  "samples")
    return 0


if __name__ == "__main__":
    sys.exit(main())
