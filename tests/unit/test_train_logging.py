"""Log lines are written whole: one write per line, newline included, so processes sharing a
stderr (torchrun's ranks, a unit under journald) cannot interleave them; ranks other than 0 log
only warnings unless asked."""

from __future__ import annotations

import io
import json
import logging
import os
from collections.abc import Iterator
from pathlib import Path

import pytest
import structlog

import huskyloc.logging as hlog


@pytest.fixture(autouse=True)
def _restore_structlog() -> Iterator[None]:
    saved = structlog.get_config()
    yield
    structlog.configure(**saved)
    structlog.contextvars.clear_contextvars()


def test_each_line_is_one_os_write_with_its_newline(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    writes: list[bytes] = []
    real_write = os.write

    def recording_write(fd: int, data: bytes) -> int:
        writes.append(bytes(data))
        return real_write(fd, data)

    monkeypatch.setattr(os, "write", recording_write)
    with open(tmp_path / "log.jsonl", "w", encoding="utf-8") as stream:
        hlog.configure_logging("info", stream=stream, json=True)
        log = structlog.get_logger("t")
        log.info("first", payload="x" * 3000, text="ünïcode")
        log.warning("second", n=2)
        log.debug("hidden")
    assert len(writes) == 2 and all(w.endswith(b"\n") and w.count(b"\n") == 1 for w in writes)
    lines = (tmp_path / "log.jsonl").read_text(encoding="utf-8").splitlines()
    assert [json.loads(line)["event"] for line in lines] == ["first", "second"]
    assert json.loads(lines[0])["text"] == "ünïcode"


def test_partial_os_writes_are_completed_in_order(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    real_write = os.write
    monkeypatch.setattr(os, "write", lambda fd, data: real_write(fd, bytes(data)[:7]))  # a slow pipe
    with open(tmp_path / "log.jsonl", "w", encoding="utf-8") as stream:
        hlog.LineWriter(stream).msg('{"event": "long line"}')
    assert (tmp_path / "log.jsonl").read_text(encoding="utf-8") == '{"event": "long line"}\n'


def test_a_stream_without_a_descriptor_gets_whole_lines() -> None:
    stream = io.StringIO()
    hlog.configure_logging("info", stream=stream, json=True)
    structlog.get_logger("t").info("one", a=1)
    assert json.loads(stream.getvalue())["event"] == "one" and stream.getvalue().endswith("}\n")


@pytest.mark.parametrize(("rank", "all_ranks", "seen"), [(0, False, ["info", "warning"]),
                                                         (1, False, ["warning"]),
                                                         (1, True, ["info", "warning"])])
def test_only_rank_zero_logs_below_warning_unless_asked(rank: int, all_ranks: bool, seen: list[str]) -> None:
    pytest.importorskip("torch")
    from huskyloc.train.runtime import rank_logging as _rank_logging

    stream = io.StringIO()
    hlog.configure_logging("info", stream=stream, json=True)
    _rank_logging(rank, all_ranks)
    log = structlog.get_logger("t")
    log.info("info")
    log.warning("warning")
    events = [json.loads(line) for line in stream.getvalue().splitlines()]
    assert [e["event"] for e in events] == seen and all(e["rank"] == rank for e in events)


def test_a_higher_level_is_never_lowered_on_other_ranks() -> None:
    pytest.importorskip("torch")
    from huskyloc.train.runtime import rank_logging as _rank_logging

    stream = io.StringIO()
    hlog.configure_logging("error", stream=stream, json=True)
    _rank_logging(1, False)
    structlog.get_logger("t").warning("warning")
    assert stream.getvalue() == ""
    assert structlog.get_logger().bind().get_effective_level() == logging.ERROR
