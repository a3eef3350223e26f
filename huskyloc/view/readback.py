"""Reading a recording back **without the SDK that wrote it**: the ``mcap`` reader library
(the ``dev`` extra) and protobuf's own descriptor handling, as any other tool would. Tests
and ``tools/bench_view.py`` check recordings with it; ``decode`` also turns a live message
(schema from the server's ``advertise``) into a dict.

``rec = read_recording("run.mcap"); rec.messages["/pose/estimate"][0].fields["pose"]["position"]["x"]``

``read_recording(path, tolerate_truncation=True)`` reads what a killed writer left (records up
to the first damaged one) instead of raising.

:func:`collect_live` is a live client written from the Foxglove WebSocket protocol spec with
the ``websockets`` package (subprotocol ``foxglove.sdk.v1``, which the SDK's server speaks, or
the older ``foxglove.websocket.v1``): it reads ``serverInfo`` and ``advertise``, subscribes to
every channel and decodes binary ``messageData`` frames (opcode 1, u32 subscription id, u64 log
time, payload).
"""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["SUBPROTOCOLS", "ChannelInfo", "Decoded", "LiveSession", "Recording", "collect_live", "decode",
           "protobuf_decoder", "read_recording"]

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")


@dataclass(frozen=True)
class ChannelInfo:
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str


@dataclass(frozen=True)
class Decoded:
    log_time_ns: int
    fields: dict[str, Any]


@dataclass
class Recording:
    path: Path
    channels: dict[str, ChannelInfo] = field(default_factory=dict)
    messages: dict[str, list[Decoded]] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    #: False when the file ended early (no summary, a cut chunk): what was read is what survived
    complete: bool = True
    error: str | None = None

    def count(self, topic: str) -> int:
        return len(self.messages.get(topic, []))


_DECODERS: dict[bytes, Any] = {}


def protobuf_decoder(schema_name: str, file_descriptor_set: bytes) -> Any:
    """A function bytes → dict for a protobuf schema given as a serialized FileDescriptorSet."""
    from google.protobuf import (  # type: ignore[import-untyped]  # no stubs in the venv
        descriptor_pb2,
        descriptor_pool,
        json_format,
        message_factory,
    )

    key = schema_name.encode() + b"\0" + file_descriptor_set
    if key not in _DECODERS:
        pool = descriptor_pool.DescriptorPool()
        fds = descriptor_pb2.FileDescriptorSet.FromString(file_descriptor_set)
        for proto in fds.file:
            pool.Add(proto)
        cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))

        def run(data: bytes) -> dict[str, Any]:
            message = cls.FromString(data)
            return dict(json_format.MessageToDict(message, preserving_proto_field_name=True,
                                                  always_print_fields_with_no_presence=True))

        _DECODERS[key] = run
    return _DECODERS[key]


def decode(message_encoding: str, schema_name: str, schema_data: bytes, data: bytes) -> dict[str, Any]:
    if message_encoding == "json":
        value = json.loads(data)
        return value if isinstance(value, dict) else {"value": value}
    if message_encoding == "protobuf":
        return dict(protobuf_decoder(schema_name, schema_data)(data))
    raise ValueError(f"unsupported message encoding {message_encoding!r}")


def read_recording(path: str | Path, *, tolerate_truncation: bool = False) -> Recording:
    """Every message of ``path``, decoded, by topic, in file order."""
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    rec = Recording(Path(path))
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with rec.path.open("rb") as handle:
        reader = StreamReader(handle, skip_magic=False, emit_chunks=False)
        records: Iterator[Any] = iter(reader.records)
        saw_footer = False
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except Exception as exc:  # a cut file ends in a damaged record
                if not tolerate_truncation:
                    raise
                rec.complete, rec.error = False, f"{type(exc).__name__}: {exc}"
                break
            kind = type(record).__name__
            saw_footer = saw_footer or kind == "Footer"
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
                schema = schemas.get(record.schema_id)
                rec.channels[record.topic] = ChannelInfo(record.topic, record.message_encoding,
                                                         schema.name if schema else "",
                                                         schema.encoding if schema else "")
                rec.messages.setdefault(record.topic, [])
            elif isinstance(record, Message):
                channel = channels[record.channel_id]
                schema = schemas.get(channel.schema_id)
                fields = decode(channel.message_encoding, schema.name if schema else "",
                                schema.data if schema else b"", record.data)
                rec.messages[channel.topic].append(Decoded(record.log_time, fields))
            elif isinstance(record, Metadata):
                rec.metadata[record.name] = dict(record.metadata)
        if not saw_footer:
            rec.complete = False
    return rec


@dataclass
class LiveSession:
    """What a live client saw: the server's info, the advertised channels (by topic) and the
    decoded messages per topic."""

    subprotocol: str | None
    server_info: dict[str, Any]
    channels: dict[str, ChannelInfo] = field(default_factory=dict)
    messages: dict[str, list[Decoded]] = field(default_factory=dict)
    #: messageData frames received in all (also those beyond the per-topic cap)
    received: int = 0

    def missing(self) -> set[str]:
        return {t for t in self.channels if not self.messages.get(t)}


def collect_live(url: str, *, timeout_s: float = 30.0, want_topics: set[str] | None = None,
                 max_messages_per_topic: int = 5, read_for_s: float = 0.0, stall: bool = False) -> LiveSession:
    """Connect, subscribe to every advertised channel, and read until every topic in
    ``want_topics`` (default: every advertised one, once advertised) has a message, or ``timeout_s``.
    ``read_for_s`` > 0: keep reading (and decoding) that long whatever arrived (a watching
    client, for benchmarks); ``stall``: subscribe, then stop reading (a slow client)."""
    return asyncio.run(_collect(url, timeout_s, want_topics, max_messages_per_topic, read_for_s, stall))


async def _collect(url: str, timeout_s: float, want: set[str] | None, cap: int, read_for_s: float,
                   stall: bool) -> LiveSession:
    import websockets

    deadline_s = time.monotonic() + (read_for_s if read_for_s > 0 else timeout_s)
    async with websockets.connect(url, subprotocols=[websockets.Subprotocol(p) for p in SUBPROTOCOLS],
                                  max_size=None, open_timeout=timeout_s) as ws:
        session = LiveSession(ws.subprotocol, {})
        by_sub: dict[int, tuple[str, str, str, bytes]] = {}
        next_sub = 1
        while time.monotonic() < deadline_s:
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=max(0.05, deadline_s - time.monotonic()))
            except (TimeoutError, websockets.ConnectionClosed):  # the time is up, or the server went
                break
            if isinstance(frame, str):
                op = json.loads(frame)
                if op.get("op") == "serverInfo":
                    session.server_info = op
                elif op.get("op") == "advertise":
                    subscriptions = []
                    for ch in op["channels"]:
                        encoding = ch.get("schemaEncoding") or ""
                        raw = ch.get("schema", "")
                        # binary schemas (protobuf) are base64 in the JSON advertise, text ones verbatim
                        data = base64.b64decode(raw) if encoding == "protobuf" else raw.encode()
                        session.channels[ch["topic"]] = ChannelInfo(ch["topic"], ch["encoding"],
                                                                    ch.get("schemaName", ""), encoding)
                        by_sub[next_sub] = (ch["topic"], ch["encoding"], ch.get("schemaName", ""), data)
                        subscriptions.append({"id": next_sub, "channelId": ch["id"]})
                        next_sub += 1
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
                    if stall:  # the server's backlog for this client fills; the socket stays open
                        await asyncio.sleep(max(0.0, deadline_s - time.monotonic()))
                        return session
                continue
            if frame[:1] != b"\x01":  # only messageData matters here (time, etc. are skipped)
                continue
            sub_id, log_time_ns = struct.unpack_from("<IQ", frame, 1)
            topic, encoding, schema_name, schema_data = by_sub[sub_id]
            session.received += 1
            got = session.messages.setdefault(topic, [])
            if len(got) < cap:
                got.append(Decoded(log_time_ns, decode(encoding, schema_name, schema_data, bytes(frame[13:]))))
            wanted = want if want is not None else set(session.channels)
            if read_for_s <= 0 and wanted and all(session.messages.get(t) for t in wanted):
                break
        return session
