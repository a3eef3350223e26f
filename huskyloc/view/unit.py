"""The systemd unit and the live view: the shipped units let the service open no IP socket
(``RestrictAddressFamilies=AF_UNIX AF_CAN AF_NETLINK``, ``IPAddressDeny=any``). Only a config
with ``view.enabled`` widens them, and only as far as its ``view.host`` needs: a loopback host
gets AF_INET/AF_INET6 with ``IPAddressAllow=localhost`` (an SSH tunnel reaches it), any other
host ``IPAddressAllow=any``. Recording (``view.record``) needs no network and changes nothing.

``widen_unit_for_view(unit_text, settings)`` returns the unit text to install.
"""

from __future__ import annotations

from huskyloc.view.settings import ViewSettings, is_loopback_host

__all__ = ["widen_unit_for_view"]

_FAMILIES = "RestrictAddressFamilies="
_DENY = "IPAddressDeny=any"


def widen_unit_for_view(unit_text: str, settings: ViewSettings) -> str:
    """``unit_text`` unchanged when the view is off; else with the address families and the IP
    allow-list its server needs (a comment says why, for whoever reads the installed unit)."""
    if not settings.enabled:
        return unit_text
    allow = "localhost" if is_loopback_host(settings.host) else "any"
    lines: list[str] = []
    for line in unit_text.splitlines():
        if line.startswith(_FAMILIES) and "AF_INET" not in line:
            lines.append(f"# view.enabled: the live view's WebSocket server on {settings.host}:{settings.port}")
            line = f"{line} AF_INET AF_INET6"
        lines.append(line)
        if line.strip() == _DENY and "IPAddressAllow=" not in unit_text:
            lines.append(f"IPAddressAllow={allow}")
    return "\n".join(lines) + "\n"
