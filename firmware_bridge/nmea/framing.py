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

import itertools
import operator
import re
import threading
from collections import Counter, deque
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

_START = re.compile(rb"[$!\xb5\xd3]")  # a sentence, a UBX sync (B5 62) or an RTCM 3 preamble
_STOP = re.compile(rb"[\r\n$!]|\xb5\x62")
_NOT_PRINTABLE = re.compile(rb"[^\x20-\x7e]")
_HEX = frozenset(b"0123456789ABCDEFabcdef")
_STANDARD_ADDRESS = re.compile(r"[A-Z][A-Z0-9][A-Z][A-Z0-9]{2,3}")
_ALNUM_RUN = re.compile(r"[A-Za-z0-9]+")
_UBX_MAX_PAYLOAD = 8192
_BINARY_BAUD = 38400
"""The slowest line a long binary frame is expected on (u-blox F9 default): a frame may take
its length at this rate to arrive, and at least ``NmeaFramer.binary_wait_s``."""
BINARY_MAX_WAIT_S = 0.5
"""The longest any binary header may hold back the bytes behind it (s): well under the 1 s after
which the serial reader drops an epoch as stale, so that a false header (three bytes, ``D3 03
FF``) cannot make the epochs behind it stale. A genuine frame longer than this at its line's
rate is read as noise (edge uses no binary message; it only keeps their payload from being read
as NMEA)."""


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
    """What the framer saw: candidate sentences, rejections by reason, noise, binary frames
    by protocol, and binary headers given up on (``binary_abandoned``: their frame did not
    complete within ``binary_wait_s``, so the bytes behind them were read as NMEA)."""

    sentences: int = 0
    rejected: Counter = field(default_factory=Counter)
    noise_bytes: int = 0
    binary_frames: Counter = field(default_factory=Counter)
    binary_abandoned: Counter = field(default_factory=Counter)

    def reject(self, reason: str) -> None:
        self.rejected[reason] += 1


def _crc24q_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 16
        for _ in range(8):
            crc <<= 1
            if crc & 0x1000000:
                crc ^= 0x1864CFB
        table.append(crc & 0xFFFFFF)
    return tuple(table)


_CRC24Q = _crc24q_table()

_EXTEND_AHEAD = 1024
"""Running checksums are extended this many bytes past what a check needs (fewer, longer
loops); each byte still enters them once."""


class _RunningChecksums:
    """Checksum states over a stretch of the stream, indexed by absolute offset, so that
    checking a candidate binary frame costs O(1) however long it is and however many
    candidates overlap: each byte enters the states once, and framing stays linear in the
    input even for a stream of false headers such as ``D3 03 FF`` repeated.

    * CRC-24Q (RTCM 3): ``crc[k]`` is the register after the bytes [origin, k); for the
      bytes [i, e), crc = crc[e] ^ shift(crc[i], e - i), shift running the register
      through zero bytes (``_shift_tables``); an intact frame, its CRC included, leaves 0.
    * UBX's 8-bit Fletcher: with ``sums`` the running byte sum and ``weighted`` the running
      sum of (offset - origin) x byte, for [a, e): ck_a = sums[e] - sums[a] and
      ck_b = (e - origin)(sums[e] - sums[a]) - (weighted[e] - weighted[a]) (mod 256).
    """

    def __init__(self):
        self.first = 0  # absolute offset of crc[0], sums[0], weighted[0]
        self.origin = 0  # absolute offset where the stretch began (all states 0)
        self.crc: list[int] = []
        self.sums: list[int] = []
        self.weighted: list[int] = []

    def _cover(self, buf, base: int, start: int, end: int) -> tuple[int, int]:
        """Indexes of the states at absolute ``start`` and ``end``; ``buf`` holds the
        stream from absolute offset ``base``."""
        i = start - self.first
        if not 0 <= i < len(self.crc):
            self.first = self.origin = start
            self.crc, self.sums, self.weighted = [0], [0], [0]
            i = 0
        j = end - self.first
        if j >= len(self.crc):
            last = self.first + len(self.crc) - 1
            data = buf[last - base : min(len(buf), end - base + _EXTEND_AHEAD)]
            table, append = _CRC24Q, self.crc.append
            state = self.crc[-1]
            for byte in data:
                state = ((state << 8) & 0xFFFFFF) ^ table[(state >> 16) ^ byte]
                append(state)
            rel = last - self.origin
            self.sums += itertools.islice(itertools.accumulate(data, initial=self.sums[-1]), 1, None)
            weighted = map(operator.mul, data, range(rel, rel + len(data)))
            self.weighted += itertools.islice(itertools.accumulate(weighted, initial=self.weighted[-1]), 1, None)
        return i, j

    def rtcm_ok(self, buf, base: int, start: int, length: int) -> bool:
        """Whether the ``length`` bytes from absolute ``start``, CRC included, are an intact
        RTCM 3 frame."""
        crc = self.crc
        i = start - self.first
        j = i + length
        if i < 0 or j >= len(crc):
            i, j = self._cover(buf, base, start, start + length)
            crc = self.crc
        t0, t1, t2, t3, t4, t5 = _SHIFT_TABLES.get(length) or _shift_tables(length)
        state = crc[i]  # run through ``length`` zero bytes, a nibble at a time
        return crc[j] == (t0[state & 15] ^ t1[(state >> 4) & 15] ^ t2[(state >> 8) & 15]
                          ^ t3[(state >> 12) & 15] ^ t4[(state >> 16) & 15] ^ t5[state >> 20])

    def ubx_checksum(self, buf, base: int, start: int, end: int) -> tuple[int, int]:
        """UBX (ck_a, ck_b) of the bytes [start, end)."""
        i, j = self._cover(buf, base, start, end)
        total = self.sums[j] - self.sums[i]
        return total & 0xFF, ((end - self.origin) * total - (self.weighted[j] - self.weighted[i])) & 0xFF

    def trim(self, base: int) -> None:
        """Forget states before ``base`` (no candidate can start there any more)."""
        dead = base - self.first
        if dead > 4096:
            dead = min(dead, len(self.crc))
            del self.crc[:dead], self.sums[:dead], self.weighted[:dead]
            self.first += dead


_SHIFT_TABLES: dict[int, tuple[tuple[int, ...], ...]] = {}  # by frame length
_SHIFT_COLUMNS: list[tuple[int, ...]] = [tuple(1 << j for j in range(24))]
_SHIFT_LOCK = threading.Lock()  # framers on several threads share the tables


def _shift_tables(n: int) -> tuple[tuple[int, ...], ...]:
    """Six nibble tables that run a CRC-24Q register through ``n`` zero bytes (the XOR of
    table k at nibble k of the register), built once per ``n`` (at most a frame's length)."""
    with _SHIFT_LOCK:
        while len(_SHIFT_COLUMNS) <= n:  # [k][j]: the register 1 << j after k zero bytes
            _SHIFT_COLUMNS.append(tuple(((c << 8) & 0xFFFFFF) ^ _CRC24Q[c >> 16] for c in _SHIFT_COLUMNS[-1]))
        columns = _SHIFT_COLUMNS[n]
    built = []
    for k in range(6):
        table = [0] * 16
        for v in range(1, 16):
            low = v & -v
            table[v] = table[v ^ low] ^ columns[4 * k + low.bit_length() - 1]
        built.append(tuple(table))
    tables = _SHIFT_TABLES[n] = tuple(built)
    return tables


def _proprietary_kind(address: str) -> str:
    """'PUBX', 'PQTMCFGMSGRATE', ...; free text after the maker code ('PSRFTXTTOW: 4')
    is cut back to 'P' plus the three-letter maker code."""
    if _ALNUM_RUN.fullmatch(address) and len(address) <= 16:
        return address
    return address[:4]


class NmeaFramer:
    """Incremental framer: ``feed`` chunks, get ``Frame`` objects back.

    The work is linear in the input: each byte is scanned once, and a candidate UBX or
    RTCM 3 frame is checked in constant time from running checksums (a stream of false
    headers costs no more than noise). A frame split across chunks at any byte, its sync
    bytes ``B5 62`` included, is reassembled.

    Parameters
    ----------
    max_length:
        Longest sentence accepted (bytes from '$' to the checksum).
    require_checksum:
        Reject sentences without ``*HH``. Some old receivers (HP 58534A) send none;
        accepting them trades safety for compatibility, so it is off by default.
    binary_wait_s:
        A UBX or RTCM 3 header holds back the bytes behind it until its frame is complete;
        with arrival times (live streams), it is given up on (one byte of noise, counted in
        ``binary_abandoned``) once it has waited this long, or its length's time at 38400
        baud if longer, and never longer than ``BINARY_MAX_WAIT_S`` (0.5 s), so that six
        crafted bytes claiming an 8 KB frame cannot blank the GPS. The wait is checked on
        every feed, an empty one (a quiet line) included.
    """

    def __init__(self, max_length: int = DEFAULT_MAX_LENGTH, require_checksum: bool = True,
                 binary_wait_s: float = 0.25):
        if max_length < 10:
            raise ValueError("max_length must be at least 10 bytes")
        self.max_length = max_length
        self.require_checksum = require_checksum
        self.binary_wait_s = binary_wait_s
        self._now: float | None = None  # arrival time of the chunk being scanned
        self.stats = FramerStats()
        self._buf = bytearray()
        self._base = 0  # absolute stream offset of _buf[0]
        self._stamps: deque = deque()  # (absolute end offset, t_mono) of each chunk fed
        self._sums = _RunningChecksums()
        self._discarding = False  # inside an over-long line, until its end

    def feed(self, data: bytes, t_mono: float | None = None) -> list[Frame]:
        """Add bytes; return the sentences completed by them."""
        if data:
            self._buf += data
            self._stamps.append((self._base + len(self._buf), t_mono))
        self._now = t_mono
        frames: list[Frame] = []
        self._consume(self._scan(frames, final=False))
        return frames

    def flush(self, t_mono: float | None = None) -> list[Frame]:
        """End of stream: classify whatever is left in the buffer. A sentence keeps the
        arrival time of the chunk that held its last byte; ``t_mono`` is used only where
        no chunk had one."""
        frames: list[Frame] = []
        pos = self._scan(frames, final=True)
        rest = bytes(self._buf[pos:])
        if rest:
            if rest[:1] in (b"$", b"!") and not self._discarding:
                self._classify(rest, ended_by_newline=False, end=len(self._buf), out=frames, default_t=t_mono)
            elif not self._discarding:
                self._noise(pos, len(self._buf))
        self._consume(len(self._buf))
        self._stamps.clear()
        self._discarding = False
        return frames

    # -- internals -------------------------------------------------------------------

    def _consume(self, pos: int) -> None:
        if pos:
            del self._buf[:pos]
            self._base += pos
        stamps = self._stamps
        while stamps and stamps[0][0] <= self._base:  # chunks wholly consumed
            stamps.popleft()
        self._sums.trim(self._base)

    def _stamp(self, end: int, default=None) -> float | None:
        """Arrival time of the chunk holding the byte before buffer position ``end``."""
        stamps = self._stamps
        if len(stamps) > 1:
            last = self._base + end - 1
            while len(stamps) > 1 and stamps[0][0] <= last:
                stamps.popleft()
        t = stamps[0][1] if stamps else None
        return default if t is None else t

    def _scan(self, out: list[Frame], final: bool) -> int:
        """Consume the buffer; return the position up to which it is done with (the rest
        is an incomplete frame, or a last ``B5`` that may begin a UBX frame). Bytes outside
        sentences and frames are counted as noise a run at a time."""
        buf = self._buf
        pos = quiet = 0  # quiet: start of the run of noise not yet counted
        n = len(buf)
        while pos < n:
            if self._discarding:
                stop = _STOP.search(buf, pos)
                if stop is None:  # all discarded, but for a last B5: half of a split UBX sync
                    return n - 1 if not final and buf[-1] == 0xB5 else n
                self._discarding = False
                pos = quiet = stop.start()
                continue
            start = _START.search(buf, pos)
            if start is None:
                self._noise(quiet, n)
                return n
            pos = start.start()
            if buf[pos] in b"$!":
                self._noise(quiet, pos)
                stop = _STOP.search(buf, pos + 1, min(n, pos + self.max_length + 1))
                if stop is None:
                    if n - pos > self.max_length:
                        self.stats.sentences += 1
                        self.stats.reject(TOO_LONG)
                        self._discarding = True
                        pos += self.max_length
                        continue
                    return pos
                end = stop.start()
                self._classify(bytes(buf[pos:end]), ended_by_newline=buf[end] in b"\r\n", end=end, out=out)
                pos = quiet = end
                continue
            total = self._binary_frame(buf, pos, final)
            if total is None:
                self._noise(quiet, pos)
                return pos
            if total > 1:  # a frame; a false start is one byte of noise
                self._noise(quiet, pos)
                quiet = pos + total
            pos += total
        self._noise(quiet, n)
        return n

    def _noise(self, start: int, end: int) -> None:
        """Count the buffer's bytes [start, end) as noise, line terminators excepted."""
        n = end - start
        if n > 0 and not (n == 2 and self._buf.startswith(b"\r\n", start)):
            buf = self._buf
            self.stats.noise_bytes += n - buf.count(b"\r", start, end) - buf.count(b"\n", start, end)

    def _binary_frame(self, buf, pos: int, final: bool) -> int | None:
        """Length of the UBX or RTCM 3 frame at ``pos``; 1 where there is none (the byte is
        noise); None where it may be one but is incomplete."""
        avail = len(buf) - pos
        if buf[pos] == 0xB5:  # UBX: B5 62 class id len16le payload ck_a ck_b
            if avail < 6:
                return 1 if final or (avail > 1 and buf[pos + 1] != 0x62) else self._wait(pos, 6, "UBX")
            if buf[pos + 1] != 0x62:
                return 1
            length = buf[pos + 4] | (buf[pos + 5] << 8)
            if length <= _UBX_MAX_PAYLOAD:
                total = 8 + length
                if avail < total:
                    return 1 if final else self._wait(pos, total, "UBX")
                at = self._base + pos
                if self._sums.ubx_checksum(buf, self._base, at + 2, at + 6 + length) == (
                        buf[pos + 6 + length], buf[pos + 7 + length]):
                    self.stats.binary_frames["UBX"] += 1
                    return total
        else:  # RTCM 3: D3, 6 zero bits, 10-bit length, payload, CRC-24Q
            if avail < 3:
                return 1 if final else self._wait(pos, 3, "RTCM3")
            if buf[pos + 1] & 0xFC == 0:
                total = 6 + (((buf[pos + 1] & 0x03) << 8) | buf[pos + 2])
                if avail < total:
                    return 1 if final else self._wait(pos, total, "RTCM3")
                if self._sums.rtcm_ok(buf, self._base, self._base + pos, total):
                    self.stats.binary_frames["RTCM3"] += 1
                    return total
        return 1

    def _wait(self, pos: int, total: int, protocol: str) -> int | None:
        """None (wait for the rest of the frame at ``pos``), or 1 (give it up: noise) once it
        has waited longer than its frame can take to arrive."""
        if self._now is None:
            return None
        at = self._base + pos
        since = next((t for end, t in self._stamps if end > at), None)  # its first byte's arrival
        wait = min(max(self.binary_wait_s, total * 10 / _BINARY_BAUD), BINARY_MAX_WAIT_S)
        if since is None or self._now - since <= wait:
            return None
        self.stats.binary_abandoned[protocol] += 1
        return 1

    def _classify(self, candidate: bytes, ended_by_newline: bool, end: int, out: list[Frame],
                  default_t: float | None = None) -> None:
        """Check one candidate sentence ending at buffer position ``end``."""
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
        out.append(Frame(talker, kind, tuple(parts[1:]), text, self._stamp(end, default_t), checksummed))
