"""See the robot: a live Foxglove view (WebSocket) and an MCAP recording of every run, written by
the same calls through the Foxglove SDK (docs/view.md).

:class:`ViewPublisher` is the one object the daemons call (never blocks the control loop);
:mod:`huskyloc.view.messages` builds Foxglove's own message types from our values;
:func:`forward_logs` puts every structlog event on ``/log``; :func:`export_dataset_mcap` turns a
dataset into a recording. The SDK is imported only when a publisher is active.
"""

from huskyloc.view.settings import DEFAULT_HOST, DEFAULT_PORT, ViewSettings, parse_view_address

__all__ = [
    "DEFAULT_HOST",
    "DEFAULT_PORT",
    "ViewPublisher",
    "ViewSettings",
    "export_dataset_mcap",
    "forward_logs",
    "parse_view_address",
]


def __getattr__(name: str) -> object:
    # lazily: `import huskyloc.view` (a CLI parser, a config check) must not load the SDK and numpy
    if name == "ViewPublisher":
        from huskyloc.view.publisher import ViewPublisher

        return ViewPublisher
    if name == "forward_logs":
        from huskyloc.view.logs import forward_logs

        return forward_logs
    if name == "export_dataset_mcap":
        from huskyloc.view.export import export_dataset_mcap

        return export_dataset_mcap
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
