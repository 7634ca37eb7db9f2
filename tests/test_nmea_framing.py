"""The framer on every kind of damage real serial lines and logs hold."""

from __future__ import annotations

from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_bridge.nmea.checksum import frame_sentence, nmea_checksum
from firmware_bridge.nmea.framing import NmeaFramer

GGA = b"$GPGGA,030719.000,3747.0873,S,17518.8938,E,1,08,1.1,59.9,M,23.7,M,,0000*7D\r\n"
RMC = b"$GPRMC,030719.000,A,3747.0873,S,17518.8938,E,0.69,181.39,311214,,,A*7D\r\n"
DAMAGED = Path(__file__).parent / "data" / "nmea" / "koganei-walk-damaged.nmea"


def frame_all(data: bytes, **options):
    framer = NmeaFramer(**options)
    frames = framer.feed(data) + framer.flush()
    return frames, framer.stats


def test_clean_sentences_are_framed_with_talker_type_and_fields():
    frames, stats = frame_all(GGA + RMC)
    assert [(f.talker, f.kind) for f in frames] == [("GP", "GGA"), ("GP", "RMC")]
    assert frames[0].fields[1] == "3747.0873"
    assert stats.sentences == 2 and not stats.rejected and stats.noise_bytes == 0


def test_checksum_is_xor_between_dollar_and_star():
    body = "GPGGA,030719.000,3747.0873,S,17518.8938,E,1,08,1.1,59.9,M,23.7,M,,0000"
    assert nmea_checksum(body) == 0x7D
    assert frame_sentence(body) == GGA


def test_lower_case_checksum_is_accepted():
    frames, stats = frame_all(GGA.replace(b"*7D", b"*7d"))
    assert len(frames) == 1 and not stats.rejected


def test_bad_checksum_is_rejected_and_counted():
    frames, stats = frame_all(GGA.replace(b"59.9", b"59.8") + RMC)
    assert [f.kind for f in frames] == ["RMC"]
    assert stats.rejected == {"bad_checksum": 1}


def test_sentence_cut_short_by_a_new_start_is_truncated_and_the_next_survives():
    frames, stats = frame_all(GGA[:30] + RMC)
    assert [f.kind for f in frames] == ["RMC"]
    assert stats.rejected == {"truncated": 1}


def test_missing_checksum_rejected_by_default_and_accepted_when_allowed():
    bare = b"$GPGGA,222449,3349.0337,S,01843.9282,E,1,07,02.31,000115.4,M,0033.3,M,,\r\n"
    frames, stats = frame_all(bare)
    assert not frames and stats.rejected == {"no_checksum": 1}
    frames, stats = frame_all(bare, require_checksum=False)
    assert len(frames) == 1 and not frames[0].checksummed


def test_over_long_line_is_rejected_without_losing_what_follows():
    frames, stats = frame_all(b"$GPTXT," + b"A" * 5000 + b"\r\n" + GGA, max_length=200)
    assert [f.kind for f in frames] == ["GGA"]
    assert stats.rejected == {"too_long": 1}


def test_binary_inside_a_sentence_is_invalid():
    frames, stats = frame_all(GGA[:20] + b"\x00\x01\x02" + GGA[20:])
    assert not frames and stats.rejected == {"invalid_char": 1}


def test_bad_header_is_rejected():
    frames, stats = frame_all(frame_sentence("gpgga,1,2"))
    assert not frames and stats.rejected == {"bad_header": 1}


def test_proprietary_sentences_keep_their_address():
    data = frame_sentence("PUBX,00,081350.00,4717.113210,N") + frame_sentence("PSRFTXTVersion GSW3.2.2 ")
    frames, stats = frame_all(data)
    assert [(f.talker, f.kind) for f in frames] == [("P", "PUBX"), ("P", "PSRF")]
    assert not stats.rejected


def test_noise_between_sentences_is_counted_not_fatal():
    frames, stats = frame_all(b"\xff\xfe junk" + GGA + b"\x00\x00" + RMC)
    assert len(frames) == 2
    assert stats.noise_bytes == 9


def _ubx(payload: bytes) -> bytes:
    body = bytes([0x01, 0x07]) + len(payload).to_bytes(2, "little") + payload
    a = b = 0
    for byte in body:
        a = (a + byte) & 0xFF
        b = (b + a) & 0xFF
    return b"\xb5\x62" + body + bytes([a, b])


def test_ubx_frame_with_a_dollar_in_its_payload_is_skipped_whole():
    frames, stats = frame_all(GGA + _ubx(b"$GPRMC,not a sentence*00\r\n") + RMC)
    assert [f.kind for f in frames] == ["GGA", "RMC"]
    assert stats.binary_frames == {"UBX": 1}
    assert stats.sentences == 2 and not stats.rejected


def _rtcm3(payload: bytes) -> bytes:
    head = bytes([0xD3, len(payload) >> 8, len(payload) & 0xFF])
    crc = 0
    for byte in head + payload:  # CRC-24Q, polynomial 0x1864CFB
        crc ^= byte << 16
        for _ in range(8):
            crc = (crc << 1) ^ (0x1864CFB if crc & 0x800000 else 0)
    return head + payload + (crc & 0xFFFFFF).to_bytes(3, "big")


def test_rtcm3_frame_is_recognised_by_its_crc():
    frame = _rtcm3(bytes([0x3E, 0xD0]) + b"$GPGGA" + bytes(10))
    frames, stats = frame_all(GGA + frame + RMC)
    assert [f.kind for f in frames] == ["GGA", "RMC"]
    assert stats.binary_frames == {"RTCM3": 1} and stats.noise_bytes == 0
    broken = frame[:-1] + bytes([frame[-1] ^ 1])
    frames, stats = frame_all(GGA + broken + RMC)
    assert [f.kind for f in frames] == ["GGA", "RMC"] and not stats.binary_frames


def test_bare_carriage_return_ends_a_sentence():
    frames, _ = frame_all(GGA[:-1] + RMC[:-1])
    assert [f.kind for f in frames] == ["GGA", "RMC"]


def test_last_sentence_without_line_end_is_kept_if_its_checksum_is_complete():
    frames, stats = frame_all(GGA + RMC[:-2])
    assert len(frames) == 2
    frames, stats = frame_all(GGA + RMC[:40])
    assert len(frames) == 1 and stats.rejected == {"truncated": 1}


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(min_value=1, max_value=4000), min_size=1, max_size=40))
def test_chunk_boundaries_do_not_change_the_result(cuts):
    data = DAMAGED.read_bytes()
    whole, whole_stats = frame_all(data)
    framer = NmeaFramer()
    frames, pos = [], 0
    for cut in cuts:
        frames += framer.feed(data[pos : pos + cut])
        pos += cut
    frames += framer.feed(data[pos:]) + framer.flush()
    assert [f.raw for f in frames] == [f.raw for f in whole]
    assert framer.stats == whole_stats
