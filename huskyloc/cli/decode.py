"""``huskyloc decode marvelmind|horizon FILE``: a raw byte capture to JSON lines on stdout,
one per decoded frame; the codec's counters as a summary on stderr."""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Any

from huskyloc.errors import InputError

__all__ = ["register"]

#: protocol -> module exposing ``decode_stream(chunks, out, err) -> int``
DECODERS = {
    "marvelmind": "huskyloc.cli.decode_marvelmind",
    "horizon": "huskyloc.cli.decode_horizon",
}
CHUNK_BYTES = 65536


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    parser = sub.add_parser("decode", parents=[common], help="decode a raw byte capture to JSON lines",
                            description=__doc__)
    parser.add_argument("protocol", choices=sorted(DECODERS),
                        help="marvelmind: a beacon's serial stream; horizon: a Husky A200 MCU's")
    parser.add_argument("file", metavar="FILE", help="raw capture; - reads stdin")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    module = importlib.import_module(DECODERS[args.protocol])
    if args.file == "-":
        return int(module.decode_stream(_chunks(sys.stdin.buffer), sys.stdout, sys.stderr))
    try:
        handle = open(args.file, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise InputError(f"{args.file}: cannot open: {exc.strerror or exc}") from exc
    with handle:
        return int(module.decode_stream(_chunks(handle), sys.stdout, sys.stderr))


def _chunks(stream: Any) -> Any:
    # read1 returns what is available now, so `cat /dev/ttyACM0 | huskyloc decode ... -` streams
    read = getattr(stream, "read1", stream.read)
    while True:
        chunk = read(CHUNK_BYTES)
        if not chunk:
            return
        yield chunk
