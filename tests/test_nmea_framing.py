"""The framer on every kind of damage real serial lines and logs hold."""

from __future__ import annotations

import random
import time
from pathlib import Path

import pytest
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


# -- issue 14: crafted bytes must not stall the framer; split frames are reassembled ------


def _stream_with_binary_frames() -> bytes:
    ubx = _ubx(b"$GPRMC,not a sentence*00\r\n" + bytes(range(40)))
    rtcm = _rtcm3(bytes([0x3E, 0xD0]) + b"$GPGGA" + bytes(30))
    return GGA + ubx + RMC + rtcm + GGA + b"\xb5" + RMC  # a lone B5 is noise


def test_binary_frames_split_at_every_byte_are_reassembled():
    data = _stream_with_binary_frames()
    whole, whole_stats = frame_all(data)
    assert [f.kind for f in whole] == ["GGA", "RMC", "GGA", "RMC"]
    assert whole_stats.binary_frames == {"UBX": 1, "RTCM3": 1} and whole_stats.noise_bytes == 1
    for cut in range(1, len(data)):  # between B5 and 62 among them
        framer = NmeaFramer()
        frames = framer.feed(data[:cut]) + framer.feed(data[cut:]) + framer.flush()
        assert [f.raw for f in frames] == [f.raw for f in whole], cut
        assert framer.stats == whole_stats, cut
    framer = NmeaFramer()  # and one byte at a time
    frames = [f for i in range(len(data)) for f in framer.feed(data[i : i + 1])] + framer.flush()
    assert [f.raw for f in frames] == [f.raw for f in whole] and framer.stats == whole_stats


def test_a_ubx_frame_split_between_b5_and_62_after_noise_or_an_over_long_line():
    ubx = _ubx(b"payload")
    for lead in (b"\x00\x01 noise", b"$GPTXT," + b"A" * 300):
        framer = NmeaFramer(max_length=200)
        cut = len(lead) + 1  # the read ends right after B5
        frames = framer.feed((lead + ubx)[:cut]) + framer.feed((lead + ubx)[cut:] + GGA) + framer.flush()
        assert [f.kind for f in frames] == ["GGA"]
        assert framer.stats.binary_frames == {"UBX": 1}, lead


def _throughput(data: bytes, chunk: int = 4096) -> float:
    framer = NmeaFramer()
    start = time.perf_counter()
    for i in range(0, len(data), chunk):
        framer.feed(data[i : i + chunk])
    framer.flush()
    return len(data) / (time.perf_counter() - start)


@pytest.mark.parametrize("pattern", [b"\xd3\x03\xff", b"\xb5\x62\x01\x07\xff\x1f"], ids=["rtcm3", "ubx"])
def test_false_binary_headers_are_framed_far_faster_than_a_115200_baud_line(pattern):
    burst = pattern * (45_000 // len(pattern))  # the 45 KB burst (5.1 kB/s before)
    frames, stats = frame_all(burst + GGA)
    assert [f.kind for f in frames] == ["GGA"] and not stats.binary_frames
    assert stats.noise_bytes == len(burst) - burst.count(b"\r") - burst.count(b"\n")
    rate = max(_throughput(burst) for _ in range(3))
    assert rate > 20 * 11_520, f"{rate / 1e3:.0f} kB/s"  # here about 1 MB/s


def test_a_sentence_keeps_the_arrival_time_of_the_chunk_that_held_its_last_byte():
    framer = NmeaFramer()
    header = b"\xd3\x00\xff"  # an RTCM 3 header: what follows waits for its 261 bytes, then its CRC
    assert framer.feed(header + GGA, t_mono=1.0) == []
    assert framer.feed(bytes(30) + RMC, t_mono=1.1) == []
    frames = framer.feed(bytes(200), t_mono=1.2)
    assert [(f.kind, f.t_mono) for f in frames] == [("GGA", 1.0), ("RMC", 1.1)]


def test_binary_frames_of_every_length_back_to_back_are_recognised():
    rng = random.Random(3)
    data, expected = b"", {"UBX": 0, "RTCM3": 0}
    for n in list(range(0, 40)) + [255, 256, 1000, 1023]:
        payload = bytes(rng.randrange(256) for _ in range(n))
        data += _rtcm3(payload) + (_ubx(payload) if n % 3 == 0 else b"") + bytes([0xD3, 0x00])[: n % 3]
        expected["RTCM3"] += 1
        expected["UBX"] += n % 3 == 0
    frames, stats = frame_all(data + GGA)
    assert [f.kind for f in frames] == ["GGA"] and stats.binary_frames == expected


def test_a_false_binary_header_holds_a_live_line_at_most_half_a_second():
    claims_8_kb = b"\xb5\x62\x01\x07\x00\x20"  # six bytes claiming an 8192-byte payload: 17 s at 4800 baud
    framer = NmeaFramer()
    assert framer.feed(claims_8_kb + GGA, t_mono=0.0) == []
    assert framer.feed(RMC, t_mono=0.4) == []
    # a quiet read (no bytes) past the limit releases what the header held back
    assert [f.kind for f in framer.feed(b"", t_mono=0.55)] == ["GGA", "RMC"]
    assert [f.kind for f in framer.feed(GGA, t_mono=0.6)] == ["GGA"]
    assert framer.stats.binary_abandoned == {"UBX": 1} and framer.stats.noise_bytes == len(claims_8_kb)
    frames, stats = frame_all(claims_8_kb + GGA + RMC)  # a file (no arrival times) waits for its end
    assert [f.kind for f in frames] == ["GGA", "RMC"] and not stats.binary_abandoned
