"""``systemd-analyze verify`` on a rendered unit file, for the unit tests of both services."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

__all__ = ["verify_unit"]


def verify_unit(unit: Path) -> None:
    """Fail on any output of ``systemd-analyze verify``; skip where the tool is missing."""
    tool = shutil.which("systemd-analyze")
    if tool is None:
        pytest.skip("systemd-analyze not installed")
    out = subprocess.run([tool, "verify", "--man=no", str(unit)], capture_output=True, text=True, timeout=60)
    # systemd 252 only warns (rc 0) on unknown keys, bad values or missing users: any output fails
    assert out.returncode == 0 and not out.stdout.strip() and not out.stderr.strip(), out.stdout + out.stderr
