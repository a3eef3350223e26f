"""Driver error tree. Lower-layer exceptions (pyserial, python-can, OpenCV) are translated at
the transport boundary and chained with ``from``::

    DriverError
     ├── TransportError            (also OSError)  port/bus could not be opened, read or written
     │    └── DeviceUnavailableError               device absent or cannot do the asked mode
     │         └── BadAddressError                 the address itself is malformed: it can never open
     ├── DeviceTimeoutError        (also TimeoutError)  no answer / no data in time
     ├── ProtocolError             (also ValueError)  the peer spoke something we cannot accept
     └── EStopLatchedError                          motion asked for while an e-stop is latched
"""

from __future__ import annotations

__all__ = [
    "BadAddressError",
    "DeviceTimeoutError",
    "DeviceUnavailableError",
    "DriverError",
    "EStopLatchedError",
    "ProtocolError",
    "TransportError",
]


class DriverError(Exception):
    """Base of every error raised by :mod:`drivers`."""


class TransportError(DriverError, OSError):
    """A port or bus could not be opened, read or written."""


class DeviceUnavailableError(TransportError):
    """The device is missing, or cannot do what was asked (mode, size, rate)."""


class BadAddressError(DeviceUnavailableError):
    """The address itself is malformed (an unknown ``scheme://``, a bad baud rate): no device
    will ever answer there, so it is a configuration mistake, not an absent device."""


class DeviceTimeoutError(DriverError, TimeoutError):
    """The device did not answer, or produced no data, within the allowed time."""


class ProtocolError(DriverError, ValueError):
    """The peer sent something that violates the protocol in a way we cannot skip."""


class EStopLatchedError(DriverError):
    """Motion was requested while an e-stop is latched; call ``release_estop()`` first."""
