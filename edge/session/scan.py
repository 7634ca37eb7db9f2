"""An MCAP file's layout, verified: every chunk found, decompressed and checked against its CRC.

MCAP (https://mcap.dev/spec): magic, then records (opcode u8, length u64 little-endian, body),
then the magic again. A Chunk holds compressed records and the CRC32 of their uncompressed
bytes; the DataEnd record closes the data section with the CRC32 of every byte before it
(0: not written); the summary that follows repeats schemas and channels and holds the
Statistics (messages per channel) and one ChunkIndex per chunk (its time span and channels);
the Footer holds the summary's offset and a CRC32 of the summary and the footer's first fields.

The data section is walked record by record. A record that does not parse (a bad opcode, a
length past the end, fields that disagree) starts a search for the next chunk, metadata or
DataEnd record by its fixed bytes, so the intact chunks after damage are read too. The summary
is taken where the footer says or, where bytes before it were deleted or inserted, just after
the DataEnd record whose summary passes the footer's CRC.
"""

from __future__ import annotations

import io
import struct
import zlib
from dataclasses import dataclass, field

from mcap.data_stream import ReadDataStream
from mcap.records import Channel, ChunkIndex, Metadata, Schema, Statistics

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX = 1, 2, 3, 4, 5, 6, 7
OP_CHUNK_INDEX, OP_ATTACHMENT, OP_STATISTICS, OP_METADATA, OP_DATA_END = 8, 9, 0x0B, 0x0C, 0x0F
FOOTER_BYTES = 1 + 8 + 20          # the footer record; the magic follows it
FOOTER_CRC_PREFIX = 1 + 8 + 8 + 8  # what of the footer its summary CRC covers
DATA_END_BYTES = 1 + 8 + 4
DATA_END_HEAD = bytes([OP_DATA_END]) + struct.pack("<Q", 4)
CHUNK_FIXED = 8 + 8 + 8 + 4        # start, end, uncompressed size, CRC: then the compression string
MAX_CHUNK_BYTES = 1 << 30          # an uncompressed size past this is damage, not data
RESYNC_PATTERNS = (                # (bytes, their offset in the record) of the records resynced to
    (struct.pack("<I", 4) + b"zstd", 9 + CHUNK_FIXED),
    (struct.pack("<I", 3) + b"lz4", 9 + CHUNK_FIXED),
    (struct.pack("<I", 7) + b"session", 9),   # the session's metadata record
    (DATA_END_HEAD, 0),
)
MAX_RESYNC_TRIES = 10_000


class NotMcap(Exception):
    """The bytes are no MCAP file: neither its leading magic nor a footer."""


class Damage(Exception):
    """A record that does not verify; the message says why in a few words."""


@dataclass
class ChunkRecord:
    """A chunk (or, with ``compression`` None, a run of records outside any chunk) and what
    verifying it found. ``channels``: channel id -> [messages, first_ns, last_ns]."""

    offset: int
    end: int
    compression: str | None
    data_start: int
    data_len: int
    uncompressed_size: int
    crc: int
    header_span: tuple[int, int] = (0, 0)     # the chunk header's message start/end (ns, not CRC'd)
    error: str | None = None
    channels: dict[int, list[int]] = field(default_factory=dict)
    indexed: dict[int, list[int]] = field(default_factory=dict)  # from the message index after it

    @property
    def first_ns(self) -> int:
        return min((c[1] for c in self.channels.values()), default=0)


@dataclass
class Layout:
    size: int
    chunks: list[ChunkRecord] = field(default_factory=list)
    metadata: list[tuple[str, dict]] = field(default_factory=list)
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    statistics: Statistics | None = None
    chunk_indexes: list[ChunkIndex] = field(default_factory=list)
    footer: bool = False                  # a footer and the trailing magic
    summary: str = "none"                 # none (not written), ok, shifted, damaged
    summary_shift: int = 0                # bytes the summary moved (footer's offset - found)
    head_magic: bool = True
    skipped: list[tuple[int, int]] = field(default_factory=list)   # unreadable ranges, skipped
    cut_at: int | None = None             # where a file without footer stops mid-record
    data_end: int | None = None           # the DataEnd record's offset
    data_crc: str = "missing"             # ok, mismatch, absent (not written), missing (no DataEnd)

    @property
    def good(self) -> list[ChunkRecord]:
        return [c for c in self.chunks if c.error is None]


def scan(mm) -> Layout:
    """The layout of an MCAP file held in ``mm`` (bytes or an mmap), every chunk verified.
    Raises NotMcap where the bytes are no MCAP file at all."""
    lay = Layout(len(mm))
    lay.head_magic = mm[:8] == MAGIC
    footer = _footer(mm)
    if not lay.head_magic and footer is None:
        raise NotMcap(f"no MCAP magic (the file starts {bytes(mm[:12])!r})")
    lay.footer = footer is not None
    limit = footer[0] if footer else lay.size
    if footer:
        start = _find_summary(mm, footer, lay)
        if start is not None:
            limit = start
    _walk(mm, 8, limit, lay)
    if lay.data_end is not None:
        (crc,) = struct.unpack_from("<I", mm, lay.data_end + 9)
        lay.data_crc = "absent" if crc == 0 else "ok" if _crc(mm, 0, lay.data_end) == crc else "mismatch"
    chunked = [ch for ch in lay.chunks if ch.compression is not None]
    # Records outside any chunk have no CRC of their own: in a chunked file they are taken only
    # where the data-section CRC vouches for them (a damaged opcode can make one of anything),
    # and last, so that they never redefine a channel.
    for ch in chunked + [ch for ch in lay.chunks if ch.compression is None]:
        try:
            if ch.compression is None and chunked and lay.data_crc != "ok":
                raise Damage("records outside any chunk, and no data-section CRC to verify them")
            _tally(chunk_records(mm, ch), ch, lay)
        except Damage as exc:
            ch.error = str(exc)
            ch.channels.clear()
    return lay


def chunk_records(mm, ch: ChunkRecord) -> bytes:
    """A chunk's records, uncompressed and checked against its CRC (raises Damage)."""
    return verified_records(bytes(mm[ch.data_start:ch.data_start + ch.data_len]), ch)


def verified_records(raw: bytes, ch: ChunkRecord) -> bytes:
    """The records of a chunk from its stored bytes ``raw``, uncompressed and checked against
    its CRC (raises Damage)."""
    if ch.compression is None:
        return raw
    out = _decompress(ch.compression, raw, ch.uncompressed_size)
    if ch.crc and zlib.crc32(out) != ch.crc:
        raise Damage("CRC mismatch")
    return out


def iter_records(buf: bytes):
    """(opcode, body start, body end) of each record in ``buf``; Damage where one is torn."""
    pos, n = 0, len(buf)
    while pos < n:
        if n - pos < 9:
            raise Damage("a torn record")
        op, length = struct.unpack_from("<BQ", buf, pos)
        end = pos + 9 + length
        if end > n:
            raise Damage("a record runs past the chunk")
        yield op, pos + 9, end
        pos = end


def _decompress(compression: str, raw: bytes, size: int) -> bytes:
    if size > MAX_CHUNK_BYTES:
        raise Damage(f"an implausible uncompressed size ({size} bytes)")
    if compression == "":
        out = raw
    elif compression == "zstd":
        import zstandard

        try:
            parts, total = [], 0
            with zstandard.ZstdDecompressor().stream_reader(raw) as stream:
                while total <= size:
                    part = stream.read(min(1 << 20, size + 1 - total))
                    if not part:
                        break
                    parts.append(part)
                    total += len(part)
            out = b"".join(parts)
        except (zstandard.ZstdError, ValueError) as exc:
            raise Damage(f"zstd: {exc}") from None
    elif compression == "lz4":
        try:
            import lz4.frame
        except ImportError:
            raise Damage("lz4 compression, and no lz4 module") from None
        try:
            out = lz4.frame.decompress(raw)
        except Exception as exc:  # lz4 raises RuntimeError, and others on some inputs: all damage
            raise Damage(f"lz4: {exc}") from None
    else:
        raise Damage(f"unknown compression {compression!r}")
    if len(out) != size:
        raise Damage(f"{len(out)} bytes uncompressed where the header says {size}")
    return out


def _tally(buf: bytes, ch: ChunkRecord, lay: Layout) -> None:
    """Count a verified chunk's messages per channel; take its schemas and channels."""
    for op, start, end in iter_records(buf):
        if op == OP_MESSAGE:
            if end - start < 22:
                raise Damage("a short message record")
            cid, _, t = struct.unpack_from("<HIQ", buf, start)
            entry = ch.channels.get(cid)
            if entry is None:
                ch.channels[cid] = [1, t, t]
            else:
                entry[0] += 1
                entry[1] = min(entry[1], t)
                entry[2] = max(entry[2], t)
        elif op == OP_SCHEMA:
            schema = _parse(Schema, buf[start:end])
            lay.schemas.setdefault(schema.id, schema)
        elif op == OP_CHANNEL:
            channel = _parse(Channel, buf[start:end])
            lay.channels.setdefault(channel.id, channel)
        else:
            raise Damage(f"record opcode {op:#04x} inside a chunk")


def _parse(cls, body: bytes):
    """A record body through the mcap library's parser, which must use every byte."""
    stream = ReadDataStream(io.BytesIO(body))
    try:
        record = cls.read(stream)
    except Exception as exc:  # EndOfFile, struct.error, UnicodeDecodeError: all mean damage
        raise Damage(f"{cls.__name__} record unreadable ({type(exc).__name__})") from None
    if stream.count != len(body):
        raise Damage(f"{cls.__name__} record of the wrong length")
    return record


def _crc(mm, start: int, end: int) -> int:
    with memoryview(mm) as view, view[start:end] as part:
        return zlib.crc32(part)


def _footer(mm) -> tuple[int, int, int] | None:
    """(footer offset, summary start, summary CRC), or None without footer and trailing magic."""
    pos = len(mm) - 8 - FOOTER_BYTES
    if pos < 8 or mm[-8:] != MAGIC:
        return None
    op, length, start, _, crc = struct.unpack_from("<BQQQI", mm, pos)
    if op != OP_FOOTER or length != 20:
        return None
    return pos, start, crc


def _find_summary(mm, footer, lay: Layout) -> int | None:
    """Read the summary; its offset (the end of the data section), or None where it is not written
    or fails its CRC everywhere it could be."""
    pos, start, crc = footer
    if start == 0:
        return None

    def verifies(s: int) -> bool:
        return 8 + DATA_END_BYTES <= s <= pos and (crc == 0 or _crc(mm, s, pos + FOOTER_CRC_PREFIX) == crc)

    found = start if verifies(start) else None
    i, tries = pos, 0
    while found is None and tries < MAX_RESYNC_TRIES:
        i = mm.rfind(DATA_END_HEAD, 8, i)
        if i < 0:
            break
        tries += 1
        if verifies(i + DATA_END_BYTES):
            found = i + DATA_END_BYTES
    if found is None:
        lay.summary = "damaged"
        return None
    try:
        _read_summary(mm, found, pos, lay)
    except Damage:
        lay.summary, lay.schemas, lay.channels, lay.statistics, lay.chunk_indexes = "damaged", {}, {}, None, []
        return None
    lay.summary = "ok" if found == start else "shifted"
    lay.summary_shift = start - found
    return found


def _read_summary(mm, start: int, end: int, lay: Layout) -> None:
    for op, body_start, body_end in iter_records(bytes(mm[start:end])):
        body = bytes(mm[start + body_start:start + body_end])
        if op == OP_SCHEMA:
            schema = _parse(Schema, body)
            lay.schemas[schema.id] = schema
        elif op == OP_CHANNEL:
            channel = _parse(Channel, body)
            lay.channels[channel.id] = channel
        elif op == OP_STATISTICS:
            lay.statistics = _parse(Statistics, body)
        elif op == OP_CHUNK_INDEX:
            lay.chunk_indexes.append(_parse(ChunkIndex, body))


def _chunk_at(mm, pos: int, limit: int, strict: bool) -> ChunkRecord | None:
    """The chunk whose record starts at ``pos``, by its inner fields; ``strict`` also wants its
    opcode and record length right (a resync candidate), else those may be damaged."""
    if pos + 9 + CHUNK_FIXED + 4 > limit:
        return None
    op, length, t0, t1, size, crc, name_len = struct.unpack_from("<BQQQQII", mm, pos)
    name_at = pos + 9 + CHUNK_FIXED + 4
    if name_len > 16 or name_at + name_len + 8 > limit:
        return None
    try:
        compression = bytes(mm[name_at:name_at + name_len]).decode("ascii")
    except UnicodeDecodeError:
        return None
    (data_len,) = struct.unpack_from("<Q", mm, name_at + name_len)
    data_start = name_at + name_len + 8
    end = data_start + data_len
    if end > limit or (strict and (op != OP_CHUNK or end != pos + 9 + length)):
        return None
    return ChunkRecord(pos, end, compression, data_start, data_len, size, crc, (t0, t1))


def _walk(mm, pos: int, limit: int, lay: Layout) -> None:
    """Every record of the data section, from ``pos`` up to ``limit``; damage is skipped."""
    last_chunk = loose = None             # the chunk message indexes attach to; a run of loose records
    while pos < limit:
        op = mm[pos]
        end = None
        if op == OP_CHUNK:
            ch = _chunk_at(mm, pos, limit, strict=False)
            if ch is not None:
                loose = None
                lay.chunks.append(ch)
                last_chunk, pos = ch, ch.end
                continue
        elif pos + 9 <= limit:
            (length,) = struct.unpack_from("<Q", mm, pos + 1)
            end = pos + 9 + length if pos + 9 + length <= limit else None
        if end is not None:
            try:
                kind = _data_record(mm, op, pos, end, lay, last_chunk)
            except Damage:
                kind = None
            if kind == "end":
                lay.data_end = pos
                return
            if kind is not None:
                if kind == "loose":
                    if loose is None:
                        loose = ChunkRecord(pos, end, None, pos, 0, 0, 0)
                        lay.chunks.append(loose)
                    loose.end, loose.data_len = end, end - loose.data_start
                else:
                    loose = None
                last_chunk = last_chunk if kind == "index" else None
                pos = end
                continue
        loose = last_chunk = None
        nxt = _resync(mm, pos, limit)
        if nxt is None:
            if lay.footer:
                lay.skipped.append((pos, limit))
            else:
                lay.cut_at = pos
            return
        lay.skipped.append((pos, nxt))
        pos = nxt


def _data_record(mm, op: int, pos: int, end: int, lay: Layout, last_chunk: ChunkRecord | None) -> str | None:
    """What the record at ``pos`` is ('loose', 'index', 'end', 'other'), taking what it holds;
    None (or Damage) where it does not belong in a data section."""
    body = bytes(mm[pos + 9:end])
    if op == OP_HEADER:
        if pos != 8:
            return None
        stream = ReadDataStream(io.BytesIO(body))
        try:
            stream.read_prefixed_string()
            stream.read_prefixed_string()
        except Exception:  # a torn or non-UTF-8 string: a damaged header
            return None
        return "other" if stream.count == len(body) else None
    if op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
        return "loose"
    if op == OP_MESSAGE_INDEX:
        if len(body) < 6:
            return None
        cid, n = struct.unpack_from("<HI", body)
        if n % 16 or 6 + n != len(body):
            return None
        times = [t for (t, _) in struct.iter_unpack("<QQ", body[6:])]
        if last_chunk is not None and times:
            last_chunk.indexed[cid] = [len(times), min(times), max(times)]
        return "index"
    if op == OP_METADATA:
        meta = _parse(Metadata, body)
        lay.metadata.append((meta.name, meta.metadata))
        return "other"
    if op == OP_ATTACHMENT:
        return "other"
    if op == OP_DATA_END:
        return "end" if len(body) == 4 else None
    return None


def _resync(mm, pos: int, limit: int) -> int | None:
    """The offset of the next chunk, session metadata or DataEnd record at or after ``pos``
    (a chunk only if it parses whole; the others after ``pos``)."""
    best = None
    for pattern, back in RESYNC_PATTERNS:
        stop = (limit if best is None else best) + back + len(pattern)   # search no further than needed
        i, tries = mm.find(pattern, pos + back, stop), 0
        while 0 <= i and tries < MAX_RESYNC_TRIES:
            c = i - back
            if c + 9 <= limit and _candidate(mm, c, pos, limit, back):
                best = c
                break
            i, tries = mm.find(pattern, i + 1, stop), tries + 1
    return best


def _candidate(mm, c: int, pos: int, limit: int, back: int) -> bool:
    op = mm[c]
    if back == 9 + CHUNK_FIXED:
        return _chunk_at(mm, c, limit, strict=True) is not None
    if c <= pos:
        return False
    (length,) = struct.unpack_from("<Q", mm, c + 1)
    if c + 9 + length > limit:
        return False
    if op == OP_DATA_END:
        return True
    if op != OP_METADATA:
        return False
    try:
        _parse(Metadata, bytes(mm[c + 9:c + 9 + length]))
    except Damage:
        return False
    return True
