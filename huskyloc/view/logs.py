"""Every structlog event on the ``/log`` channel (``foxglove.Log``): a structlog processor that
hands a copy of each event to the publisher and passes the event on unchanged.

``with forward_logs(publisher): ...`` puts the processor into the configured chain just before
the renderer (the last processor), and takes it out again on exit. Events below the configured
level never reach processors, so the view sees what stderr sees.
"""

from __future__ import annotations

from collections.abc import Iterator, MutableMapping
from contextlib import contextmanager
from typing import Any

import structlog

from huskyloc.view.publisher import ViewPublisher

__all__ = ["ViewLogForwarder", "forward_logs"]


class ViewLogForwarder:
    """structlog processor: ``publisher.log_event(event, now)``, then the event, untouched."""

    def __init__(self, publisher: ViewPublisher):
        self.publisher = publisher

    def __call__(self, logger: Any, method_name: str, event_dict: MutableMapping[str, Any]) -> MutableMapping[str, Any]:
        event = dict(event_dict)
        event.setdefault("level", method_name)
        self.publisher.log_event(event)  # stamped now, on the daemon's clock
        return event_dict


@contextmanager
def forward_logs(publisher: ViewPublisher) -> Iterator[ViewLogForwarder]:
    """Forward structlog events to ``publisher`` while the block runs (nothing if it is inert)."""
    forwarder = ViewLogForwarder(publisher)
    if not publisher.active:
        yield forwarder
        return
    previous = list(structlog.get_config()["processors"])
    chain = [*previous[:-1], forwarder, previous[-1]] if previous else [forwarder]
    structlog.configure(processors=chain)
    try:
        yield forwarder
    finally:
        current = list(structlog.get_config()["processors"])
        structlog.configure(processors=[p for p in current if p is not forwarder])
