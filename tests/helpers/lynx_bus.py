"""A second connection to a Lynx (A300) CAN bus that records what the host puts on the wire, so
tests assert on frames on the bus, not on the driver's internals."""

from __future__ import annotations

import threading
import time

import can

from drivers.errors import ProtocolError
from drivers.husky.lynx import LynxFrame, SystemProtection, VelocityDemand, decode

__all__ = ["LynxRecorder"]


class LynxRecorder:
    """Every host -> controller frame (velocity demands, system protection broadcasts) in the
    order it crossed the bus, with its arrival time (``time.monotonic()``) and raw message."""

    def __init__(self, interface: str, channel: str):
        self._bus = can.Bus(interface=interface, channel=channel)
        self._lock = threading.Lock()
        self._records: list[tuple[float, VelocityDemand | SystemProtection, can.Message]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            message = self._bus.recv(timeout=0.05)
            if message is None:
                continue
            try:
                frame = decode(message)
            except ProtocolError:
                continue
            if isinstance(frame, VelocityDemand | SystemProtection):
                with self._lock:
                    self._records.append((time.monotonic(), frame, message))

    def frames(self) -> list[LynxFrame]:
        """Demands and protection broadcasts, in wire order."""
        with self._lock:
            return [f for _, f, _ in self._records]

    @property
    def protection(self) -> list[tuple[float, SystemProtection]]:
        """(arrival time, frame) of every system protection broadcast."""
        with self._lock:
            return [(t, f) for t, f, _ in self._records if isinstance(f, SystemProtection)]

    def _demands(self) -> list[tuple[float, VelocityDemand, can.Message]]:
        with self._lock:
            return [(t, f, m) for t, f, m in self._records if isinstance(f, VelocityDemand)]

    def demands_since(self, t_s: float, node_id: int | None = None) -> list[tuple[float, float]]:
        """(arrival time, rad/s) of the demands that arrived at or after ``t_s`` (one node's, or all)."""
        return [(t, f.velocity_radps) for t, f, _ in self._demands()
                if t >= t_s and (node_id is None or f.node_id == node_id)]

    def latest(self) -> dict[int, float]:
        """Each node's newest demand (rad/s)."""
        return {f.node_id: f.velocity_radps for _, f, _ in self._demands()}

    def messages(self) -> list[can.Message]:
        """The raw demand messages, in wire order."""
        return [m for _, _, m in self._demands()]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._bus.shutdown()
