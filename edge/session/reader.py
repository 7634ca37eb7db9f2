"""Read a session: every channel's messages in log-time order, decoded, and nothing damaged.

Opening a session verifies it whole (``scan``: every chunk against its CRC, the data section
and the summary against theirs) and says what it found in ``integrity`` (``integrity.py``):
``intact``, ``truncated`` (a recording killed mid-write: all but the chunk being written are
read) or ``damaged`` (chunks that fail their CRC or do not decompress are skipped, every intact
one is read, and what was lost is counted per topic). A message returned always comes from a
chunk that passed its CRC. What is no MCAP file at all (an empty file, random bytes, an ONNX
model, NMEA text) raises ``SessionError``, a ``ValueError`` naming the file and why.
"""

from __future__ import annotations

import base64
import heapq
import json
import logging
import mmap
import os
from collections.abc import Iterator
from dataclasses import dataclass

from . import format as fmt
from .integrity import SessionIntegrity, assess
from .scan import OP_MESSAGE, ChunkRecord, Damage, NotMcap, iter_records, scan, verified_records

log = logging.getLogger(__name__)
_reported: set[tuple] = set()      # files whose damage this process has already warned about


class SessionError(ValueError):
    """The file is no session, or changed while being read: the message names it and why."""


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
    """The message decoded; None if its bytes do not decode (the raw bytes stay): a message
    its writer got wrong, as every stored byte passed its chunk's CRC."""
    try:
        return _decode_or_raise(topic, schema_name, encoding, raw)
    except Exception:  # bad JSON, bad base64, bad protobuf: the writer's, not the disk's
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
    """A session, verified on opening. ``quiet``: the caller reports the damage itself (else
    a damaged or truncated file is logged once per process, as a warning)."""

    def __init__(self, path: str | os.PathLike, quiet: bool = False):
        self.path = os.fspath(path)
        with open(self.path, "rb") as handle:
            st = os.fstat(handle.fileno())
            if st.st_size == 0:
                raise SessionError(f"{self.path}: not a session: the file is empty")
            with mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ) as mm:
                try:
                    self._layout = scan(mm)
                except NotMcap as exc:
                    raise SessionError(f"{self.path}: not a session (MCAP): {exc}") from None
        self.integrity: SessionIntegrity = assess(self._layout)
        self.recovered = not self.integrity.intact      # read in part: truncated or damaged
        self.metadata: dict = {}
        for name, meta in self._layout.metadata:
            if name == "session":
                self.metadata = _parse_metadata(meta)
        key = (os.path.realpath(self.path), st.st_size, st.st_mtime_ns)
        if not self.integrity.intact and key not in _reported:
            _reported.add(key)
            if not quiet:
                log.warning("%s: %s", self.path, self.integrity.summary())

    def messages(self, topics: list[str] | None = None) -> Iterator[SessionMessage]:
        """Every message (of ``topics``, if given) of the verified chunks, in log-time order
        (messages of the same time in file order)."""
        lay = self._layout
        wanted = {cid for cid, c in lay.channels.items() if topics is None or c.topic in topics}
        chunks = sorted((ch.first_ns, ch.offset, ch) for ch in lay.good if wanted & ch.channels.keys())
        heap: list = []
        order = 0
        with open(self.path, "rb") as handle:
            for first_ns, _, ch in chunks:
                while heap and heap[0][0] < first_ns:
                    yield heapq.heappop(heap)[2]
                for m in self._chunk_messages(handle, ch, wanted):
                    heapq.heappush(heap, (m.log_time_ns, order, m))
                    order += 1
            while heap:
                yield heapq.heappop(heap)[2]

    def _chunk_messages(self, handle, ch: ChunkRecord, wanted: set[int]) -> list[SessionMessage]:
        handle.seek(ch.data_start)
        try:
            buf = verified_records(handle.read(ch.data_len), ch)
        except Damage as exc:
            raise SessionError(f"{self.path}: changed while being read (chunk at byte {ch.offset}: {exc})") from None
        out = []
        for op, start, end in iter_records(buf):
            if op != OP_MESSAGE:
                continue
            cid = int.from_bytes(buf[start:start + 2], "little")
            if cid not in wanted:
                continue
            t = int.from_bytes(buf[start + 6:start + 14], "little")
            raw = buf[start + 22:end]
            channel = self._layout.channels[cid]
            schema = self._layout.schemas.get(channel.schema_id)
            out.append(SessionMessage(channel.topic, t, _decode(channel.topic, schema.name if schema else None,
                                                                channel.message_encoding, raw), raw))
        return out

    def info(self) -> dict:
        """Channels with message counts and rates, duration, metadata, and the integrity report."""
        lay = self._layout
        per: dict[str, list[int]] = {}
        for ch in lay.good:
            for cid, (n, t0, t1) in ch.channels.items():
                if cid not in lay.channels:
                    continue
                e = per.setdefault(lay.channels[cid].topic, [0, t0, t1])
                e[0], e[1], e[2] = e[0] + n, min(e[1], t0), max(e[2], t1)
        first = min((e[1] for e in per.values()), default=None)
        last = max((e[2] for e in per.values()), default=None)
        duration = (last - first) / 1e9 if first is not None else 0.0
        channels = {}
        for topic, (n, t0, t1) in sorted(per.items()):
            span = (t1 - t0) / 1e9
            channels[topic] = {"messages": n, "rate_hz": round((n - 1) / span, 3) if span > 0 else None}
        return {"file": self.path, "duration_s": round(duration, 3), "recovered": self.recovered,
                "start_ns": first, "channels": channels, "metadata": self.metadata,
                "integrity": self.integrity.to_json()}


def _parse_metadata(raw: dict) -> dict:
    out = {}
    for k, v in raw.items():
        try:
            out[k] = json.loads(v)
        except (TypeError, ValueError):
            out[k] = v
    return out
