"""What the live view and the recording do: the ``view`` config section's value, and the
``--view [HOST:]PORT`` argument.

``parse_view_address("8765") == ("127.0.0.1", 8765)``; ``parse_view_address("0.0.0.0:9000")``
binds every interface (an explicit choice, logged by the publisher);
``parse_view_address("[::1]:8765") == ("::1", 8765)``.
"""

from __future__ import annotations

import argparse
import ipaddress
from dataclasses import dataclass
from typing import Any

__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "ViewSettings", "add_view_argument", "is_loopback_host",
           "parse_view_address", "settings_from_config", "view_overrides"]

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765


@dataclass(frozen=True, slots=True)
class ViewSettings:
    """Live server (``enabled``, ``host``, ``port``; port 0 picks a free one) and recording (``record``)."""

    enabled: bool = False
    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    record: bool = True
    #: camera frames published at most this often (a JPEG each; the rest are skipped)
    camera_max_hz: float = 2.0
    jpeg_quality: int = 70
    #: messages waiting for the publisher thread; a full queue drops (and counts), never blocks
    queue_size: int = 512
    #: the recording is flushed (chunk closed, file written) this often: what a SIGKILL can cost
    flush_interval_s: float = 1.0
    #: MCAP chunk target (uncompressed bytes); a chunk is also closed by every flush
    chunk_size_bytes: int = 1 << 20
    #: per WebSocket client: outgoing messages buffered before the SDK drops the oldest
    client_backlog: int = 256

    def __post_init__(self) -> None:
        # the config section validates with file and key; this guards direct construction
        if not 0 <= self.port <= 65535:
            raise ValueError(f"view port: expected 0..65535, got {self.port}")
        if not self.host:
            raise ValueError("view host: empty")
        for name in ("camera_max_hz", "flush_interval_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"view {name}: must be > 0")
        for name in ("queue_size", "chunk_size_bytes", "client_backlog"):
            if getattr(self, name) < 1:
                raise ValueError(f"view {name}: must be >= 1")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"view jpeg_quality: expected 1..100, got {self.jpeg_quality}")


def is_loopback_host(host: str) -> bool:
    """``localhost`` or a loopback address (127.0.0.0/8, ::1): reachable from this machine only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # a name: it may resolve anywhere
        return False


def parse_view_address(text: str, default_host: str = DEFAULT_HOST) -> tuple[str, int]:
    """``PORT``, ``HOST:PORT`` or ``[IPV6]:PORT`` → (host, port); ValueError names what is wrong."""
    text = text.strip()
    host, _, port_text = text.rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    elif ":" in host:
        raise ValueError(f"{text!r}: an IPv6 host needs brackets, e.g. [::1]:{DEFAULT_PORT}")
    if not port_text.isdigit():
        raise ValueError(f"{text!r}: expected [HOST:]PORT with PORT a number 0..65535")
    port = int(port_text)
    if port > 65535:
        raise ValueError(f"{text!r}: port {port} is above 65535")
    if text.rpartition(":")[1] and not host:
        raise ValueError(f"{text!r}: empty host before ':'")
    return (host or default_host), port


def _view_address(text: str) -> tuple[str, int]:
    try:
        return parse_view_address(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_view_argument(parser: argparse.ArgumentParser) -> None:
    """``--view [HOST:]PORT`` on a verb (capture, nav, sim devices)."""
    parser.add_argument("--view", type=_view_address, metavar="[HOST:]PORT",
                        help=f"serve a live Foxglove view on HOST:PORT (HOST defaults to {DEFAULT_HOST}; "
                        "another address is reachable from the network and is logged); docs/view.md")


def view_overrides(args: argparse.Namespace) -> list[str]:
    """``--view`` as the ``--set`` overrides it stands for (after the user's own ``--set``)."""
    address = getattr(args, "view", None)
    if address is None:
        return []
    host, port = address
    # quoted: YAML would read some hosts ("::1", a bare number) as something other than a string
    return ["view.enabled=true", f"view.host={host!r}", f"view.port={port}"]


def settings_from_config(section: Any) -> ViewSettings:
    """The ``view`` config section (any object with ``enabled``, ``host``, ``port``, ``record``)."""
    return ViewSettings(enabled=bool(section.enabled), host=str(section.host), port=int(section.port),
                        record=bool(section.record))
