"""NMEA 0183 checksum: XOR of every byte between the start character and '*'."""

from __future__ import annotations

MAX_SENTENCE_LEN = 82
"""Longest sentence NMEA 0183 allows, counting the start character and CR LF."""


def nmea_checksum(body: bytes | str) -> int:
    """XOR of the bytes of ``body`` (the text between '$' and '*')."""
    if isinstance(body, str):
        body = body.encode("ascii")
    value = 0
    for byte in body:
        value ^= byte
    return value


def frame_sentence(body: str, start: str = "$") -> bytes:
    """Wrap ``body`` as ``$body*HH\\r\\n`` with an upper-case hex checksum."""
    return f"{start}{body}*{nmea_checksum(body):02X}\r\n".encode("ascii")
