"""Riding out a lost device link (a USB glitch) without ever driving blind.

A loose USB cable or a brown-out of an adapter drops the link for a second or two; the
drivers reopen it on their own (:mod:`drivers.husky.a200`, :mod:`drivers.husky.a300`,
:mod:`drivers.marvelmind.reader`). The daemons treat a lost link in three steps:

1. stop at once, as before (the base's command timeout has already zeroed the wheels);
2. wait, stopped, up to a grace (``base.reconnect_grace_s`` in nav, ``beacon.reconnect_grace_s``
   in capture; 0 restores the old immediate safety stop) for the link to come back;
3. if it answers again as the *same device* (:func:`device_identity`: the A200's platform
   serial and firmware, the A300's answering nodes, the hedgehog's address), go on: nav
   re-reads odometry, re-estimates the pose and resumes the current waypoint; otherwise it
   is a safety stop (exit 3), which systemd does not restart.

:class:`LinkMonitor` is that decision on an injected clock, fed one observation at a time,
so both daemons' loops (blocking in nav, per frame in capture) share it.
"""

from __future__ import annotations

from collections.abc import Mapping

import structlog

from drivers.clock import Clock
from huskyloc.errors import SafetyStopError

__all__ = ["IDENTITY_KEYS", "BaseLinkLostError", "LinkMonitor", "device_identity"]

log = structlog.get_logger(__name__)

#: the keys of a device's ``info()`` (or of a beacon fix) that say *which* device answers;
#: everything else there (URL, port, counters) may change across a replug
IDENTITY_KEYS = ("model", "revision", "serial", "hardware_id", "firmware", "protocol", "address")


class BaseLinkLostError(SafetyStopError):
    """The base's link is gone mid-route (its status says only ``disconnected``) and the base
    has been stopped. A safety stop, unless whoever catches it waits for the link within the
    grace (:class:`LinkMonitor`). Not :class:`drivers.link.LinkLostError`, the driver-level
    transport loss that the drivers' reconnecting readers handle themselves."""


def device_identity(info: Mapping[str, object]) -> dict[str, object]:
    """The identifying part of ``info`` (:data:`IDENTITY_KEYS` that are present)."""
    return {key: info[key] for key in IDENTITY_KEYS if key in info}


class LinkMonitor:
    """Tracks one device link against ``grace_s`` of ``clock`` time.

    :meth:`observe` is fed ``connected`` (and the device's identity) whenever the caller looks;
    it returns True while the link is up, False while it is down within the grace, and raises
    :class:`SafetyStopError` when the link has been down longer than ``grace_s`` or came back
    as another device. While lost, a device whose identity cannot be confirmed yet (a key it
    had before is missing) counts as still down.
    """

    def __init__(self, name: str, grace_s: float, clock: Clock):
        if not grace_s >= 0.0:
            raise ValueError(f"grace_s must be >= 0, got {grace_s}")
        self.name = name
        self.grace_s = grace_s
        self.clock = clock
        self.identity: dict[str, object] = {}
        self.lost_since_s: float | None = None
        #: the latest reason given while lost (named in the safety stop)
        self.reason = ""
        #: clock seconds of every outage that ended with the link back
        self.outages_s: list[float] = []

    @property
    def lost(self) -> bool:
        return self.lost_since_s is not None

    def observe(self, connected: bool, identity: Mapping[str, object] | None = None, *, reason: str = "") -> bool:
        now_s = self.clock.monotonic()
        current = device_identity(identity or {})
        if connected and self.lost_since_s is not None:
            changed = {k: (v, current[k]) for k, v in self.identity.items() if k in current and current[k] != v}
            if changed:
                detail = ", ".join(f"{k} {old!r} -> {new!r}" for k, (old, new) in changed.items())
                log.error("link.identity_changed", device=self.name, changed=detail)
                raise SafetyStopError(f"{self.name} link came back as a different device ({detail})")
            connected = all(k in current for k in self.identity)  # else: not confirmed yet
        if connected:
            if self.lost_since_s is not None:
                outage_s = now_s - self.lost_since_s
                self.outages_s.append(outage_s)
                self.lost_since_s = None
                log.warning("link.restored", device=self.name, outage_s=round(outage_s, 3), **current)
            self.identity.update(current)
            return True
        if reason:
            self.reason = reason
        if self.lost_since_s is None:
            self.lost_since_s = now_s
            log.warning("link.lost", device=self.name, grace_s=self.grace_s, reason=reason)
        down_s = now_s - self.lost_since_s
        if down_s > self.grace_s:
            log.error("link.gave_up", device=self.name, down_s=round(down_s, 3), grace_s=self.grace_s)
            raise SafetyStopError(f"{self.name} link lost for {down_s:.1f} s, longer than the reconnect grace "
                                  f"({self.grace_s:g} s){': ' + self.reason if self.reason else ''}")
        return False
