"""A200 link: a bad-checksum NAK is answered by an immediate retransmission (spec §4.2), also
with the default ``ack_match: type`` although the NAK echoes type 0 (the MCU cannot know the
type of a frame whose checksum failed).

The fake MCU on a pty is told to see the next host frame(s) with a bad CRC and NAK them. The
ACK timeout is set to 60 s, so a send that finishes at all within the test's (generous)
deadline cannot have waited for it: what the test checks is the count of transmissions, NAKs
and ACKs, never a time margin.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from drivers.errors import DeviceTimeoutError
from drivers.fake.husky_a200 import FakeA200
from drivers.husky.horizon import HorizonFrame
from drivers.husky.horizon_link import HorizonLink, LinkSettings
from drivers.husky.horizon_messages import Ack, MaxSpeed
from helpers import wait_until

pytestmark = pytest.mark.timeout(60)

NEVER_S = 60.0  # the ACK timeout: far beyond any deadline below


@pytest.fixture
def mcu(tmp_path: Path) -> Iterator[FakeA200]:
    with FakeA200(link_path=tmp_path / "husky") as fake:
        fake.faults.nak_bad_crc = True
        yield fake


@pytest.fixture
def link(mcu: FakeA200) -> Iterator[HorizonLink]:
    # the link alone (no A200Base): nothing but the probe is sent, so the corrupted frame is the probe
    link = HorizonLink(mcu.path, lambda *_: None, settings=LinkSettings(ack_timeout_s=NEVER_S, ack_retries=1))
    link.open()
    yield link
    link.close()


def _send_in_thread(link: HorizonLink, frame: HorizonFrame) -> dict[str, Ack | Exception]:
    result: dict[str, Ack | Exception] = {}

    def run() -> None:
        try:
            result["ack"] = link.send(frame)
        except Exception as exc:  # handed to the test thread
            result["error"] = exc

    threading.Thread(target=run, daemon=True).start()
    assert wait_until(lambda: result, 10.0), "the send waited for the ACK timeout instead of retrying on the NAK"
    return result


def test_checksum_nak_is_retransmitted_at_once(mcu: FakeA200, link: HorizonLink) -> None:
    probe = MaxSpeed(0.9, 0.9).frame()
    mcu.faults.corrupt_rx_frames = 1
    result = _send_in_thread(link, probe)
    ack = result.get("ack")
    assert isinstance(ack, Ack) and ack.ok, result
    c = link.counters
    assert (c.frames_sent, c.retransmits, c.naks, c.acks, c.stray_acks) == (2, 1, 1, 1, 0)
    assert mcu.faults.corrupt_rx_frames == 0
    # the MCU took exactly one good copy: the corrupted one was refused, the retry accepted
    assert sum(1 for _, f in mcu.host_frames() if f == probe) == 1


def test_only_checksum_naks_end_in_a_timeout_like_error(mcu: FakeA200, link: HorizonLink) -> None:
    mcu.faults.corrupt_rx_frames = 2  # both transmissions (1 + ack_retries) are corrupted
    result = _send_in_thread(link, MaxSpeed(0.9, 0.9).frame())
    error = result.get("error")
    assert isinstance(error, DeviceTimeoutError), result
    assert "2 bad-checksum NAKs" in str(error)
    c = link.counters
    assert (c.frames_sent, c.naks, c.acks, c.stray_acks) == (2, 2, 0, 0)
