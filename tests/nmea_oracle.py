"""Independent counts of checksum-valid sentences, for checking the project's reader.

Deliberately naive and separate from firmware_bridge: a regular expression over the
raw bytes and a direct XOR, and pynmeagps as a second, independent parser.
"""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path

_SENTENCE = re.compile(rb"\$([A-Z][A-Z0-9])(GGA|RMC),([^*\r\n$]*)\*([0-9A-Fa-f]{2})")


def plain_checksum_counts(data: bytes) -> Counter:
    """GGA and RMC sentences whose checksum is right, by type."""
    counts: Counter = Counter()
    for m in _SENTENCE.finditer(data):
        body = m.group(1) + m.group(2) + b"," + m.group(3)
        x = 0
        for ch in body:
            x ^= ch
        if x == int(m.group(4), 16):
            counts[m.group(2).decode()] += 1
    return counts


def pynmeagps_counts(path: Path) -> Counter:
    """GGA and RMC sentences pynmeagps accepts with checksum validation."""
    from pynmeagps import ERR_IGNORE, VALCKSUM, NMEAReader

    counts: Counter = Counter()
    with open(path, "rb") as handle:
        for _raw, msg in NMEAReader(handle, nmeaonly=False, quitonerror=ERR_IGNORE, validate=VALCKSUM):
            if msg is not None and msg.msgID in ("GGA", "RMC"):
                counts[msg.msgID] += 1
    return counts
