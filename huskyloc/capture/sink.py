"""The durable end of capture: a thread that hands samples to :class:`DatasetWriter` so the
frame loop never waits on JPEG encoding or fsync.

Crash safety is the writer's (DESIGN.md §5): one sample at a time is in flight on disk, so a
kill costs at most that one (plus the ones still queued in memory, which never reached the
disk and leave no trace). :meth:`SampleSink.submit` refuses instead of blocking when the queue
is full; the caller then does not mark the trigger, so the next frame triggers again.

A failed write (:class:`~huskyloc.fileio.DiskFullError` on a full disk) ends the thread with
nothing of that sample on disk; :attr:`SampleSink.error` holds it for the frame loop, which
stops the capture, and ``stats.written`` stays equal to the rows in ``poses.csv``.
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass

import structlog

from huskyloc.dataset import DatasetWriter, Sample, SampleRow

__all__ = ["SampleSink", "SinkStats"]

log = structlog.get_logger(__name__)


@dataclass
class SinkStats:
    written: int = 0
    refused: int = 0
    #: seconds from submit (the trigger) to the row being durable, per sample (real time: an
    #: I/O measurement, independent of a simulated clock)
    latencies_s: list[float] | None = None


class SampleSink:
    """``sink.submit(sample)`` from the frame loop; ``sink.close()`` drains and closes."""

    def __init__(self, writer: DatasetWriter, *, queue_size: int = 32, keep_latencies: bool = True):
        self.writer = writer
        self._queue: queue.Queue[tuple[Sample, float] | None] = queue.Queue(maxsize=queue_size)
        self.stats = SinkStats(latencies_s=[] if keep_latencies else None)
        self.error: BaseException | None = None
        self.last_row: SampleRow | None = None
        self._thread = threading.Thread(target=self._run, name="capture-writer", daemon=True)
        self._thread.start()
        self._closed = False

    @property
    def pending(self) -> int:
        return self._queue.qsize()

    def submit(self, sample: Sample) -> bool:
        """Queue a sample; False when the queue is full or the writer failed."""
        if self.error is not None or self._closed:
            return False
        try:
            self._queue.put_nowait((sample, time.perf_counter()))
        except queue.Full:
            self.stats.refused += 1
            return False
        return True

    def submit_wait(self, sample: Sample) -> bool:
        """Queue a sample, waiting for room while the writer works (the end of a session, when
        nothing else needs the loop); False only when the writer failed or was closed."""
        while self.error is None and not self._closed and self._thread.is_alive():
            try:
                self._queue.put((sample, time.perf_counter()), timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            sample, t_submit = item
            try:
                self.last_row = self.writer.append(sample)
            except BaseException as exc:  # surfaced to the frame loop, which stops the capture
                self.error = exc
                log.error("capture.write_failed", error=str(exc))
                return
            self.stats.written += 1
            if self.stats.latencies_s is not None:
                self.stats.latencies_s.append(time.perf_counter() - t_submit)

    def close(self, session_fields: dict[str, object] | None = None) -> None:
        """Write what is queued, stop the thread and close the dataset (idempotent);
        ``session_fields`` are added to this session's entry in ``dataset.yaml``."""
        if self._closed:
            return
        self._closed = True
        while self._thread.is_alive():  # a failed writer thread has already returned
            try:
                self._queue.put(None, timeout=0.1)
                break
            except queue.Full:
                continue
        self._thread.join()
        sessions = self.writer.manifest.get("sessions") or []
        if session_fields and sessions:
            sessions[-1].update(session_fields)
        self.writer.close()
