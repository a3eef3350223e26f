"""The service's error tree; the CLI maps it to exit codes (DESIGN.md §7)::

    HuskylocError                      exit 1 (runtime failure)
     ├── InputError     (ValueError)   exit 2: bad arguments or input files (names the file)
     │    └── ConfigError              exit 2: bad config (names the file and key path)
     ├── SafetyStopError                exit 3 (EXIT_SAFETY_STOP): a daemon stopped the base for
     │                                  safety (e-stop, collisions, a lost link); the systemd
     │                                  units list 3 in RestartPreventExitStatus= (DESIGN.md §8.3)
     ├── fileio.DiskFullError           exit 4: no space left (capture is not restarted on it)
     └── (drivers.errors.DriverError is also mapped to exit 1 by the CLI)

``nav`` exits 5 (EXIT_WAYPOINTS_MISSED) when its route ran to the end but reached fewer
waypoints than it visited (the summary's last line says which); the nav unit does not restart
on it (driving the same route again would not reach them either).

A closed stdout pipe (``huskyloc dataset info D | head -1``) ends the verb quietly with 141,
as a tool killed by SIGPIPE.
"""

from __future__ import annotations

__all__ = ["EXIT_SAFETY_STOP", "EXIT_WAYPOINTS_MISSED", "ConfigError", "HuskylocError", "InputError", "SafetyStopError"]

#: the exit status of a safety stop, for every daemon: systemd must not restart into motion
EXIT_SAFETY_STOP = 3
#: the exit status of a nav route that ended with waypoints given up (not a failure of the service)
EXIT_WAYPOINTS_MISSED = 5


class HuskylocError(Exception):
    """Base of the service's own errors."""

    exit_code = 1


class InputError(HuskylocError, ValueError):
    """Bad arguments or input files; the message names the file (and offset or key)."""

    exit_code = 2


class ConfigError(InputError):
    """A config file or ``--set`` override is invalid; names the file and the key path."""

    def __init__(self, source: str, key_path: str, message: str):
        self.source = source
        self.key_path = key_path
        self.message = message
        where = f"{source}: {key_path}" if key_path else source
        super().__init__(f"{where}: {message}")


class SafetyStopError(HuskylocError):
    """A daemon stopped the base because a safety condition was not met (exit 3)."""

    exit_code = EXIT_SAFETY_STOP
