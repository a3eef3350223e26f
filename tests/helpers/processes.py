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


def view_url_from(proc: subprocess.Popen[str], lines: list[str]) -> str:
    """Read ``proc``'s stderr (JSON log lines, kept in ``lines``) until its live view says where
    it listens (``view.server_started``); the WebSocket URL. Fails with the log's tail if the
    process ends first."""
    import json

    assert proc.stderr is not None
    for line in proc.stderr:
        lines.append(line)
        event = json.loads(line) if line.startswith("{") else {}
        if event.get("event") == "view.server_started":
            url = str(event["url"])
            assert url.startswith("ws://127.0.0.1:"), url
            return url
    raise AssertionError("the view never started:\n" + "".join(lines[-20:]))
