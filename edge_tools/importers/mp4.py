"""Just enough of ISO base media (MP4) to find a track's samples: boxes, sample tables.

A box is a 32-bit size and a four-character type; ``moov/trak/mdia/minf/stbl`` hold the
sample description (``stsd``), sizes (``stsz``), chunk offsets (``stco``/``co64``), the
sample-to-chunk map (``stsc``) and durations (``stts``); ``mdhd`` gives the timescale.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

CONTAINERS = {b"moov", b"trak", b"mdia", b"minf", b"stbl", b"edts", b"dinf", b"udta"}


@dataclass
class Box:
    kind: bytes
    offset: int  # of the payload in the file
    size: int  # of the payload
    children: list["Box"]

    def find(self, *path: bytes) -> "Box | None":
        node = self
        for kind in path:
            node = next((c for c in node.children if c.kind == kind), None)
            if node is None:
                return None
        return node


def parse_boxes(data: bytes, start: int = 0, end: int | None = None) -> list[Box]:
    end = len(data) if end is None else end
    out, pos = [], start
    while pos + 8 <= end:
        size, kind = struct.unpack(">I4s", data[pos:pos + 8])
        header = 8
        if size == 1:
            size = struct.unpack(">Q", data[pos + 8:pos + 16])[0]
            header = 16
        elif size == 0:
            size = end - pos
        if size < header or pos + size > end:
            break  # a truncated or corrupt box: stop here
        payload = pos + header
        children = parse_boxes(data, payload, pos + size) if kind in CONTAINERS else []
        out.append(Box(kind, payload, size - header, children))
        pos += size
    return out


@dataclass
class Track:
    handler: bytes
    codec: bytes
    timescale: int
    sample_offsets: list[int]
    sample_sizes: list[int]
    sample_times: list[float]  # seconds from the track start
    sample_durations: list[float]


def tracks(data: bytes) -> list[Track]:
    top = parse_boxes(data)
    moov = next((b for b in top if b.kind == b"moov"), None)
    if moov is None:
        raise ValueError("not an MP4 file: no moov box")
    out = []
    for trak in (c for c in moov.children if c.kind == b"trak"):
        mdia = trak.find(b"mdia")
        stbl = trak.find(b"mdia", b"minf", b"stbl")
        if mdia is None or stbl is None:
            continue
        hdlr = mdia.find(b"hdlr")
        handler = data[hdlr.offset + 8:hdlr.offset + 12] if hdlr else b"????"
        mdhd = mdia.find(b"mdhd")
        version = data[mdhd.offset]
        timescale = struct.unpack(">I", data[mdhd.offset + (20 if version else 12):][:4])[0]
        stsd = stbl.find(b"stsd")
        codec = data[stsd.offset + 12:stsd.offset + 16] if stsd else b"????"
        sizes = _stsz(data, stbl.find(b"stsz"))
        offsets = _sample_offsets(data, stbl, sizes)
        durations = _stts(data, stbl.find(b"stts"), len(sizes))
        times, t = [], 0
        for d in durations:
            times.append(t / timescale)
            t += d
        out.append(Track(handler, codec, timescale, offsets, sizes, times, [d / timescale for d in durations]))
    return out


def _stsz(data, box) -> list[int]:
    size, count = struct.unpack(">II", data[box.offset + 4:box.offset + 12])
    if size:
        return [size] * count
    return list(struct.unpack(f">{count}I", data[box.offset + 12:box.offset + 12 + 4 * count]))


def _stts(data, box, n) -> list[int]:
    count = struct.unpack(">I", data[box.offset + 4:box.offset + 8])[0]
    out = []
    for i in range(count):
        c, d = struct.unpack(">II", data[box.offset + 8 + 8 * i:box.offset + 16 + 8 * i])
        out += [d] * c
    return (out + [out[-1] if out else 0] * n)[:n]


def _sample_offsets(data, stbl, sizes) -> list[int]:
    co = stbl.find(b"stco") or stbl.find(b"co64")
    count = struct.unpack(">I", data[co.offset + 4:co.offset + 8])[0]
    fmt = ">I" if co.kind == b"stco" else ">Q"
    width = 4 if co.kind == b"stco" else 8
    chunks = [struct.unpack(fmt, data[co.offset + 8 + width * i:co.offset + 8 + width * (i + 1)])[0]
              for i in range(count)]
    stsc = stbl.find(b"stsc")
    entries = struct.unpack(">I", data[stsc.offset + 4:stsc.offset + 8])[0]
    runs = [struct.unpack(">III", data[stsc.offset + 8 + 12 * i:stsc.offset + 20 + 12 * i]) for i in range(entries)]
    offsets, sample = [], 0
    for ci, chunk_offset in enumerate(chunks, 1):
        per_chunk = next(r[1] for r in reversed(runs) if r[0] <= ci)
        pos = chunk_offset
        for _ in range(per_chunk):
            if sample >= len(sizes):
                break
            offsets.append(pos)
            pos += sizes[sample]
            sample += 1
    return offsets
