"""structlog set-up, done once by the entry point: JSON lines when stderr is not a TTY
(journald, CI), a readable console renderer on a TTY."""

from __future__ import annotations

import logging
import os
import sys
from typing import Any, TextIO

import structlog

__all__ = ["LineWriter", "configure_logging"]

LEVELS = ("debug", "info", "warning", "error")


class LineWriter:
    """structlog's output: each event is written whole, newline included, in **one** write.

    Several processes share one stderr (the ranks of ``torchrun``, a unit's children under
    journald); ``print`` writes a line as two writes and a buffered stream may split it, so their
    lines interleave into invalid JSON. A stream with a file descriptor gets one ``os.write`` per
    line (atomic on a pipe up to PIPE_BUF, 4 KiB; larger lines are written in full, in order), a
    stream without one (a test's StringIO) one ``write`` and a flush.
    """

    def __init__(self, stream: TextIO):
        self._stream = stream

    def msg(self, message: str) -> None:
        line = message + "\n"
        try:
            fd = self._stream.fileno()
        except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation is both
            self._stream.write(line)
            self._stream.flush()
            return
        self._stream.flush()  # what others wrote through the stream goes out first, in order
        data = line.encode(getattr(self._stream, "encoding", None) or "utf-8", errors="backslashreplace")
        while data:
            data = data[os.write(fd, data):]

    log = debug = info = warn = warning = error = err = critical = fatal = failure = exception = msg


def _line_writer_factory(stream: TextIO) -> Any:
    return lambda *_args: LineWriter(stream)


class _StdlibHandler(logging.Handler):
    """Stdlib ``logging`` records (PyOpenGL, onnxruntime, torch, ...) rendered by structlog's
    renderer and written through :class:`LineWriter`, so that stderr off a TTY stays pure JSON
    lines instead of gaining a plain ``No OpenGL_accelerate module loaded`` among them."""

    def __init__(self, writer: LineWriter, level: int):
        super().__init__(level)
        self._writer = writer

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self._writer.msg(self.format(record))
        except Exception:
            self.handleError(record)


#: third-party loggers whose INFO lines are start-up chatter, not events of ours
QUIET_LOGGERS = ("OpenGL",)


def _route_stdlib_logging(processors: list[structlog.typing.Processor], level: int, out: TextIO) -> None:
    *pre_chain, renderer = processors
    handler = _StdlibHandler(LineWriter(out), level)
    handler.setFormatter(structlog.stdlib.ProcessorFormatter(
        foreign_pre_chain=[structlog.stdlib.add_logger_name, *pre_chain],
        processors=[structlog.stdlib.ProcessorFormatter.remove_processors_meta, renderer]))
    root = logging.getLogger()
    for old in list(root.handlers):
        root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel(level)
    for name in QUIET_LOGGERS:
        logging.getLogger(name).setLevel(max(level, logging.WARNING))


def configure_logging(level: str = "info", *, stream: TextIO | None = None,
                      json: bool | None = None) -> None:
    out = stream if stream is not None else sys.stderr
    use_json = (not out.isatty()) if json is None else json
    numeric = logging.getLevelNamesMapping()[level.upper()]
    processors: list[structlog.typing.Processor] = [
        structlog.contextvars.merge_contextvars,
        structlog.processors.add_log_level,
        structlog.processors.TimeStamper(fmt="iso", utc=True),
        structlog.processors.StackInfoRenderer(),
    ]
    if use_json:
        processors += [structlog.processors.dict_tracebacks,
                       structlog.processors.JSONRenderer(sort_keys=False)]
    else:
        processors += [structlog.dev.ConsoleRenderer(colors=False)]
    _route_stdlib_logging(processors, numeric, out)
    structlog.configure(
        processors=processors,
        wrapper_class=structlog.make_filtering_bound_logger(numeric),
        logger_factory=_line_writer_factory(out),
        cache_logger_on_first_use=False,
    )
