"""Cut NMEA 0183 sentences out of an arbitrary byte stream.

The framer accepts chunks of bytes as they arrive from a serial port or a file and
returns checksummed sentences. It survives what real receivers and real logs hold:
binary noise, lines cut short by a new ``$``, lines that never end, missing or
lower-case checksums, proprietary ``$P`` sentences and interleaved binary protocols.
u-blox UBX and RTCM 3 frames are recognised by their own checksums and skipped whole,
so that a ``$`` inside their payload does not start a false sentence.

Everything that is not passed on is counted: rejected sentences by reason, bytes of
noise between sentences, and binary frames by protocol.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass, field

from .checksum import nmea_checksum

# Rejection reasons (the keys of FramerStats.rejected).
BAD_CHECKSUM = "bad_checksum"
NO_CHECKSUM = "no_checksum"
TRUNCATED = "truncated"
TOO_LONG = "too_long"
INVALID_CHAR = "invalid_char"
BAD_HEADER = "bad_header"

DEFAULT_MAX_LENGTH = 1024
"""Longest sentence accepted, from the start character to the checksum, in bytes.

NMEA 0183 allows 82 including CR LF, but real receivers exceed it: high-precision GGA
and Quectel PGLOR reach about 120, a u-blox PUBX,03 satellite table over 400. The limit
only guards against lines that never end."""

_START = re.compile(rb"[$!]|\xb5\x62|\xd3")
_STOP = re.compile(rb"[\r\n$!]|\xb5\x62")
_NOT_PRINTABLE = re.compile(rb"[^\x20-\x7e]")
_HEX = frozenset(b"0123456789ABCDEFabcdef")
_STANDARD_ADDRESS = re.compile(r"[A-Z][A-Z0-9][A-Z][A-Z0-9]{2,3}")
_ALNUM_RUN = re.compile(r"[A-Za-z0-9]+")
_UBX_MAX_PAYLOAD = 8192


@dataclass(frozen=True)
class Frame:
    """One sentence that passed framing, checksum and header checks.

    ``talker`` is the two-letter talker ('GP', 'GN', ...) or 'P' for proprietary
    sentences; ``kind`` is the sentence type ('GGA', ...) or the whole address of a
    proprietary sentence ('PUBX', 'PGRME', ...). ``fields`` excludes the address.
    ``t_mono`` is the host's monotonic clock when the chunk holding the sentence's
    last byte arrived (seconds), or None for data without arrival times.
    """

    talker: str
    kind: str
    fields: tuple[str, ...]
    raw: bytes
    t_mono: float | None = None
    checksummed: bool = True


@dataclass
class FramerStats:
    """What the framer saw: candidate sentences, rejections by reason, noise."""

    sentences: int = 0
    rejected: Counter = field(default_factory=Counter)
    noise_bytes: int = 0
    binary_frames: Counter = field(default_factory=Counter)

    def reject(self, reason: str) -> None:
        self.rejected[reason] += 1


def _crc24q(data: bytes) -> int:
    crc = 0
    for byte in data:
        crc ^= byte << 16
        for _ in range(8):
            crc <<= 1
            if crc & 0x1000000:
                crc ^= 0x1864CFB
    return crc & 0xFFFFFF


def _ubx_checksum(data: bytes) -> tuple[int, int]:
    a = b = 0
    for byte in data:
        a = (a + byte) & 0xFF
        b = (b + a) & 0xFF
    return a, b


def _proprietary_kind(address: str) -> str:
    """'PUBX', 'PQTMCFGMSGRATE', ...; free text after the maker code ('PSRFTXTTOW: 4')
    is cut back to 'P' plus the three-letter maker code."""
    if _ALNUM_RUN.fullmatch(address) and len(address) <= 16:
        return address
    return address[:4]


def _noise_count(segment: bytes) -> int:
    """Bytes outside sentences, not counting line terminators."""
    return len(segment) - segment.count(b"\r") - segment.count(b"\n")


class NmeaFramer:
    """Incremental framer: ``feed`` chunks, get ``Frame`` objects back.

    Parameters
    ----------
    max_length:
        Longest sentence accepted (bytes from '$' to the checksum).
    require_checksum:
        Reject sentences without ``*HH``. Some old receivers (HP 58534A) send none;
        accepting them trades safety for compatibility, so it is off by default.
    """

    def __init__(self, max_length: int = DEFAULT_MAX_LENGTH, require_checksum: bool = True):
        if max_length < 10:
            raise ValueError("max_length must be at least 10 bytes")
        self.max_length = max_length
        self.require_checksum = require_checksum
        self.stats = FramerStats()
        self._buf = b""
        self._discarding = False  # inside an over-long line, until its end

    def feed(self, data: bytes, t_mono: float | None = None) -> list[Frame]:
        """Add bytes; return the sentences completed by them."""
        self._buf += data
        frames: list[Frame] = []
        self._buf = self._scan(self._buf, t_mono, frames, final=False)
        return frames

    def flush(self, t_mono: float | None = None) -> list[Frame]:
        """End of stream: classify whatever is left in the buffer."""
        frames: list[Frame] = []
        rest = self._scan(self._buf, t_mono, frames, final=True)
        if rest:
            if rest[:1] in (b"$", b"!") and not self._discarding:
                self._classify(rest, ended_by_newline=False, t_mono=t_mono, out=frames)
            elif not self._discarding:
                self.stats.noise_bytes += _noise_count(rest)
        self._buf = b""
        self._discarding = False
        return frames

    # -- internals -------------------------------------------------------------------

    def _scan(self, buf: bytes, t_mono, out: list[Frame], final: bool) -> bytes:
        """Consume ``buf``; return the unconsumed tail (an incomplete frame)."""
        pos = 0
        n = len(buf)
        while pos < n:
            if self._discarding:
                stop = _STOP.search(buf, pos)
                if stop is None:
                    return b""
                self._discarding = False
                pos = stop.start()
                continue
            start = _START.search(buf, pos)
            if start is None:
                self.stats.noise_bytes += _noise_count(buf[pos:])
                return b""
            self.stats.noise_bytes += _noise_count(buf[pos : start.start()])
            pos = start.start()
            lead = buf[pos]
            if lead in b"$!":
                stop = _STOP.search(buf, pos + 1, min(n, pos + self.max_length + 1))
                if stop is None:
                    if n - pos > self.max_length:
                        self.stats.sentences += 1
                        self.stats.reject(TOO_LONG)
                        self._discarding = True
                        pos += self.max_length
                        continue
                    return buf[pos:]
                end = stop.start()
                self._classify(
                    buf[pos:end], ended_by_newline=buf[end] in b"\r\n", t_mono=t_mono, out=out
                )
                pos = end
                continue
            consumed = self._binary_frame(buf, pos, final)
            if consumed is None:
                return buf[pos:]
            pos += consumed
        return b""

    def _binary_frame(self, buf: bytes, pos: int, final: bool) -> int | None:
        """Bytes consumed by a UBX or RTCM 3 frame at ``pos``; None if incomplete."""
        avail = len(buf) - pos
        if buf[pos] == 0xB5:  # UBX: B5 62 class id len16le payload ck_a ck_b
            if avail < 6:
                return self._incomplete(final)
            length = buf[pos + 4] | (buf[pos + 5] << 8)
            if length <= _UBX_MAX_PAYLOAD:
                total = 8 + length
                if avail < total:
                    return self._incomplete(final)
                ck = _ubx_checksum(buf[pos + 2 : pos + 6 + length])
                if ck == (buf[pos + 6 + length], buf[pos + 7 + length]):
                    self.stats.binary_frames["UBX"] += 1
                    return total
        else:  # RTCM 3: D3, 6 zero bits, 10-bit length, payload, CRC-24Q
            if avail < 3:
                return self._incomplete(final)
            if buf[pos + 1] & 0xFC == 0:
                length = ((buf[pos + 1] & 0x03) << 8) | buf[pos + 2]
                total = 6 + length
                if avail < total:
                    return self._incomplete(final)
                crc = int.from_bytes(buf[pos + 3 + length : pos + total], "big")
                if _crc24q(buf[pos : pos + 3 + length]) == crc:
                    self.stats.binary_frames["RTCM3"] += 1
                    return total
        self.stats.noise_bytes += 1
        return 1

    def _incomplete(self, final: bool) -> int | None:
        if final:
            self.stats.noise_bytes += 1
            return 1
        return None

    def _classify(self, candidate: bytes, ended_by_newline: bool, t_mono, out: list[Frame]) -> None:
        stats = self.stats
        stats.sentences += 1
        text = candidate.rstrip(b" \t")
        if _NOT_PRINTABLE.search(text):
            stats.reject(INVALID_CHAR)
            return
        star = text.rfind(b"*")
        checksummed = star >= 0
        if checksummed:
            digits = text[star + 1 :]
            body = text[1:star]
            if len(digits) != 2 or not all(d in _HEX for d in digits):
                stats.reject(BAD_CHECKSUM if ended_by_newline else TRUNCATED)
                return
            if int(digits, 16) != nmea_checksum(body):
                stats.reject(BAD_CHECKSUM)
                return
        else:
            if self.require_checksum or not ended_by_newline:
                stats.reject(NO_CHECKSUM if ended_by_newline else TRUNCATED)
                return
            body = text[1:]
        parts = body.decode("ascii").split(",")
        address = parts[0]
        if address[:1] == "P":  # 'P' + a maker's mnemonic + free-form data
            talker, kind = "P", _proprietary_kind(address)
        elif _STANDARD_ADDRESS.fullmatch(address):
            talker, kind = address[:2], address[2:]
        else:
            stats.reject(BAD_HEADER)
            return
        out.append(Frame(talker, kind, tuple(parts[1:]), text, t_mono, checksummed))
