"""Child processes in tests."""

from __future__ import annotations

import subprocess
from typing import Any

__all__ = ["reap"]


def reap(proc: subprocess.Popen[Any]) -> None:
    """For ``finally:`` blocks: kill the child if it still runs, wait for it, close its pipes."""
    if proc.poll() is None:
        proc.kill()
        proc.wait()
    for stream in (proc.stdin, proc.stdout, proc.stderr):
        if stream is not None:
            stream.close()
