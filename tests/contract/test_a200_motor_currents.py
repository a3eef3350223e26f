"""The A200's drive currents (DATA_SYSTEM_STATUS) as the optional contact evidence
``Base.motor_currents_a()``; backends that report none say ``None``."""

from __future__ import annotations

from pathlib import Path

from drivers.fake.husky_a200 import FakeA200
from drivers.husky.a200 import A200Base, A200Settings
from helpers import wait_until


def test_a200_reports_its_left_and_right_drive_currents(tmp_path: Path) -> None:
    with FakeA200(link_path=tmp_path / "husky") as fake:
        base = A200Base(fake.path, A200Settings(status_hz=20))
        try:
            assert wait_until(lambda: base.motor_currents_a() is not None, timeout_s=10.0)
            currents = base.motor_currents_a()
            # the fake reports (MCU, left, right) = (1.2, 0.5 + 4|v|, 0.5 + 4|v|): at rest 0.5 A
            assert currents is not None and len(currents) == 2
            assert all(abs(a - 0.5) < 0.02 for a in currents)
        finally:
            base.close()
