"""Stop signals (huskyloc.safety.signals), the one helper capture and nav install: SIGINT,
SIGTERM and SIGHUP ask for a stop; a repeat interrupts (capture) or asks again (nav); the
previous handlers come back; outside the main thread nothing is installed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from structlog.testing import capture_logs

from huskyloc.safety import STOP_SIGNALS, StopSignals


def _raise(signum: signal.Signals) -> None:
    os.kill(os.getpid(), signum)  # delivered to the main thread before kill() returns here


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_each_stop_signal_asks_for_a_stop_and_the_handlers_are_restored(signum: signal.Signals) -> None:
    asked: list[str] = []
    before = signal.getsignal(signum)
    with StopSignals(asked.append).installed() as signals:
        assert signal.getsignal(signum) == signals.handler
        _raise(signum)
    assert asked == [signum.name] and signals.received == [signum.name]
    assert signal.getsignal(signum) == before
    assert set(STOP_SIGNALS) == {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}


def test_a_repeated_signal_interrupts_where_asked() -> None:
    asked: list[str] = []
    with StopSignals(asked.append).installed():
        _raise(signal.SIGTERM)
        with pytest.raises(KeyboardInterrupt):
            _raise(signal.SIGHUP)
    assert asked == ["SIGTERM"]
    with StopSignals(asked.append, repeat_interrupts=False).installed():
        _raise(signal.SIGTERM)
        _raise(signal.SIGINT)
    assert asked == ["SIGTERM", "SIGTERM", "SIGINT"]


def test_on_stop_can_abandon_start_up_and_be_re_pointed() -> None:
    class AbandonedError(Exception):
        pass

    def abandon(name: str) -> None:
        raise AbandonedError(name)

    asked: list[str] = []
    with StopSignals(abandon, repeat_interrupts=False).installed() as signals:
        with pytest.raises(AbandonedError, match="SIGHUP"):
            _raise(signal.SIGHUP)
        signals.on_stop = asked.append
        _raise(signal.SIGTERM)
    assert asked == ["SIGTERM"]


def test_nothing_is_installed_outside_the_main_thread_or_when_disabled() -> None:
    seen: list[object] = []

    def in_thread() -> None:
        with StopSignals(print).installed() as signals:  # would raise ValueError if it tried
            seen.append(signal.getsignal(signal.SIGTERM) == signals.handler)

    thread = threading.Thread(target=in_thread)
    thread.start()
    thread.join()
    with StopSignals(print).installed(enabled=False) as signals:
        seen.append(signal.getsignal(signal.SIGTERM) == signals.handler)
    assert seen == [False, False]


def test_the_handler_logs_nothing_and_the_signals_are_logged_on_the_way_out() -> None:
    asked: list[str] = []
    with capture_logs() as logs, StopSignals(asked.append, repeat_interrupts=False).installed():
        _raise(signal.SIGTERM)
        assert logs == []  # a log from the handler can deadlock (module doc; the next test)
        _raise(signal.SIGINT)
        assert logs == []
    assert asked == ["SIGTERM", "SIGINT"]
    assert logs == [{"event": "daemon.signals", "received": ["SIGTERM", "SIGINT"], "log_level": "info"}]


# the live view forwards every log event to its queue; the signal lands while the main thread
# is inside that queue's put (the navigator publishes every tick), i.e. holding its mutex
_SIGNAL_IN_A_PUT = """
import os, signal, structlog, sys
from pathlib import Path
from huskyloc.safety import StopSignals
from huskyloc.view.logs import forward_logs
from huskyloc.view.publisher import ViewPublisher
from huskyloc.view.settings import ViewSettings
structlog.configure(processors=[structlog.processors.JSONRenderer()],
                    logger_factory=structlog.PrintLoggerFactory(sys.stderr))
asked = []
with ViewPublisher(ViewSettings(), mcap_path=Path(sys.argv[1]), verb="test") as pub, forward_logs(pub):
    with StopSignals(asked.append, repeat_interrupts=False).installed():
        with pub._queue.mutex:
            os.kill(os.getpid(), signal.SIGTERM)
assert asked == ["SIGTERM"], asked
print("stopped")
"""


def test_a_signal_while_the_view_queue_is_locked_stops_without_a_deadlock(tmp_path: Path) -> None:
    try:
        done = subprocess.run([sys.executable, "-c", _SIGNAL_IN_A_PUT, str(tmp_path / "run.mcap")],
                              capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail("the signal handler deadlocked on the view queue's lock")
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "stopped"
    assert '"daemon.signals"' in done.stderr
