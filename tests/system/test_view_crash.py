"""Crash safety of the recording: SIGKILL a process writing an MCAP and read what is left with
the ``mcap`` reader library. The publisher closes a chunk and flushes the file every
``view.flush_interval_s`` (1 s default), so everything up to the last flush must read back;
what the writer had after it is lost (measured and printed: ``pytest -s``)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import reap
from huskyloc.view.readback import read_recording

REPO = Path(__file__).resolve().parents[2]

#: poses at ~200 Hz; every 50 it waits for a flush and says how many are durable
WRITER = r"""
import sys, time
from pathlib import Path
from huskyloc.logging import configure_logging
from huskyloc.view import ViewPublisher, ViewSettings
configure_logging("warning")  # stdout carries the counts only
pub = ViewPublisher(ViewSettings(record=True, flush_interval_s=float(sys.argv[2])), mcap_path=Path(sys.argv[1]),
                    verb="crash")
i = 0
while True:
    pub.pose("estimate", 0.001 * i, 0.0, 0.0, time.monotonic())
    pub.status(time.monotonic(), state="drive")
    i += 1
    if i % 50 == 0 and i <= int(sys.argv[3]):
        if not pub.flush(timeout_s=60.0):  # a loaded machine is slow, never wrong
            sys.exit(3)
        print("durable", i, flush=True)
    elif i % 50 == 0:
        print("submitted", i, flush=True)
    time.sleep(0.005)
"""


@pytest.mark.timeout(120)
@pytest.mark.parametrize("flush_interval_s", [1.0, 0.2])
def test_sigkill_leaves_everything_up_to_the_last_flush(tmp_path: Path, flush_interval_s: float) -> None:
    path = tmp_path / "killed.mcap"
    durable_target = 300
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path), str(flush_interval_s), str(durable_target)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    durable = submitted = 0
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            word, count = line.split()
            if word == "durable":
                durable = int(count)
            else:
                submitted = int(count)
            if submitted >= durable_target + 150:  # killed mid-chunk, between two flushes
                break
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        reap(proc)
    assert proc.returncode == -signal.SIGKILL
    rec = read_recording(path, tolerate_truncation=True)
    assert not rec.complete  # no footer: the writer never closed
    survived = rec.count("/pose/estimate")
    assert survived >= durable == durable_target
    times = [m.log_time_ns for m in rec.messages["/pose/estimate"]]
    assert times == sorted(times)
    xs = [m.fields["pose"]["position"].get("x", 0.0) for m in rec.messages["/pose/estimate"]]
    assert xs == [0.001 * i for i in range(survived)]  # a prefix, nothing torn or reordered
    print(f"\nSIGKILL, flush_interval_s={flush_interval_s}: {survived} of >= {submitted} poses read back "
          f"({path.stat().st_size} bytes; durable by flush: {durable}; error: {rec.error})")
