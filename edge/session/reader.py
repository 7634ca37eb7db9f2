"""Read a session: every channel's messages in log-time order, decoded.

A complete file is read through its index. A file cut short (a recording killed
mid-write) has no summary: it is then read record by record up to the last complete
chunk, and ``recovered`` says so.
"""

from __future__ import annotations

import base64
import json
import os
from collections.abc import Iterator
from dataclasses import dataclass

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.stream_reader import StreamReader

from . import format as fmt


@dataclass(frozen=True)
class SessionMessage:
    topic: str
    log_time_ns: int
    data: object  # a protobuf message, or a dict for JSON channels
    raw: bytes

    @property
    def t_s(self) -> float:
        return self.log_time_ns / 1e9


def _decode(topic: str, schema_name: str | None, encoding: str, raw: bytes):
    """The message decoded; None if its bytes are damaged (the raw bytes stay)."""
    try:
        return _decode_or_raise(topic, schema_name, encoding, raw)
    except Exception:  # a flipped bit inside an otherwise readable chunk
        return None


def _decode_or_raise(topic: str, schema_name: str | None, encoding: str, raw: bytes):
    if encoding == "json":
        data = json.loads(raw)
        if isinstance(data, dict) and "data_b64" in data:     # raw bytes: the NMEA in and out
            data["bytes"] = base64.b64decode(data["data_b64"])
        return data
    if encoding == "protobuf" and schema_name in fmt.PROTOBUF_CLASSES:
        return fmt.PROTOBUF_CLASSES[schema_name].FromString(raw)
    return raw


class SessionReader:
    def __init__(self, path: str | os.PathLike):
        self.path = os.fspath(path)
        self.recovered = False
        self.metadata: dict = {}
        self._records: list[SessionMessage] | None = None
        with open(self.path, "rb") as handle:
            try:
                reader = SeekingReader(handle)
                summary = reader.get_summary()
                if summary is None:
                    raise McapError("no summary")
                for meta in reader.iter_metadata():
                    if meta.name == "session":
                        self.metadata = _parse_metadata(meta.metadata)
            except Exception:  # a file cut short: no footer, no summary
                self.recovered = True
                self._records = self._read_truncated()

    def _read_truncated(self) -> list[SessionMessage]:
        schemas, channels, out = {}, {}, []
        with open(self.path, "rb") as handle:
            try:
                for record in StreamReader(handle).records:
                    kind = type(record).__name__
                    if kind == "Schema":
                        schemas[record.id] = record
                    elif kind == "Channel":
                        channels[record.id] = record
                    elif kind == "Metadata" and record.name == "session":
                        self.metadata = _parse_metadata(record.metadata)
                    elif kind == "Message":
                        out.append(self._message(schemas, channels, record))
            except Exception:  # the torn last chunk
                pass
        out.sort(key=lambda m: m.log_time_ns)
        return out

    @staticmethod
    def _message(schemas, channels, record) -> SessionMessage:
        channel = channels[record.channel_id]
        schema = schemas.get(channel.schema_id)
        return SessionMessage(channel.topic, record.log_time,
                              _decode(channel.topic, schema.name if schema else None, channel.message_encoding,
                                      record.data), record.data)

    def messages(self, topics: list[str] | None = None) -> Iterator[SessionMessage]:
        """Every message (of ``topics``, if given) in log-time order."""
        wanted = set(topics) if topics else None
        if self._records is not None:
            for m in self._records:
                if wanted is None or m.topic in wanted:
                    yield m
            return
        with open(self.path, "rb") as handle:
            reader = SeekingReader(handle)
            for schema, channel, message in reader.iter_messages(topics=list(wanted) if wanted else None,
                                                                 log_time_order=True):
                yield SessionMessage(channel.topic, message.log_time,
                                     _decode(channel.topic, schema.name if schema else None,
                                             channel.message_encoding, message.data), message.data)

    def info(self) -> dict:
        """Channels with message counts and rates, duration, metadata."""
        per: dict[str, dict] = {}
        first = last = None
        for m in self.messages():
            entry = per.setdefault(m.topic, {"messages": 0, "first_ns": m.log_time_ns, "last_ns": m.log_time_ns})
            entry["messages"] += 1
            entry["last_ns"] = m.log_time_ns
            first = m.log_time_ns if first is None else min(first, m.log_time_ns)
            last = m.log_time_ns if last is None else max(last, m.log_time_ns)
        duration = (last - first) / 1e9 if first is not None else 0.0
        channels = {}
        for topic, e in sorted(per.items()):
            span = (e["last_ns"] - e["first_ns"]) / 1e9
            channels[topic] = {"messages": e["messages"],
                               "rate_hz": round((e["messages"] - 1) / span, 3) if span > 0 else None}
        return {"file": self.path, "duration_s": round(duration, 3), "recovered": self.recovered,
                "start_ns": first, "channels": channels, "metadata": self.metadata}


def _parse_metadata(raw: dict) -> dict:
    out = {}
    for k, v in raw.items():
        try:
            out[k] = json.loads(v)
        except (TypeError, ValueError):
            out[k] = v
    return out
