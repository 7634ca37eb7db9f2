"""What we emit: valid, short enough, accepted by pynmeagps, read back exactly."""

from __future__ import annotations

import datetime as dt

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pynmeagps import VALCKSUM, VALMSGID, NMEAReader

from edge.angles import abs_angle_error
from firmware_bridge.nmea.checksum import MAX_SENTENCE_LEN, frame_sentence, nmea_checksum
from firmware_bridge.nmea.encode import SENTENCE_ORDER, encode_epoch, validate_sentence_set
from firmware_bridge.nmea.fix import GpsFix
from firmware_bridge.nmea.reader import NmeaReader

finite = dict(allow_nan=False, allow_infinity=False)
optional = lambda s: st.none() | s  # noqa: E731


@st.composite
def fixes(draw):
    return GpsFix(
        utc=draw(st.datetimes(min_value=dt.datetime(2000, 1, 1), max_value=dt.datetime(2079, 12, 31),
                              timezones=st.just(dt.timezone.utc))),
        lat_deg=draw(st.floats(-89.999999, 89.999999, **finite)),
        lon_deg=draw(st.floats(-179.999999, 179.999999, **finite)),
        alt_msl_m=draw(optional(st.floats(-500, 9000, **finite))),
        geoid_sep_m=draw(optional(st.floats(-110, 90, **finite))),
        quality=draw(st.sampled_from([0, 1, 2, 4, 5, 6])),
        satellites=draw(optional(st.integers(0, 40))),
        hdop=draw(optional(st.floats(0.5, 99.99, **finite))),
        pdop=draw(optional(st.floats(0.5, 99.99, **finite))),
        vdop=draw(optional(st.floats(0.5, 99.99, **finite))),
        speed_mps=draw(optional(st.floats(0, 100, **finite))),
        course_deg=draw(optional(st.floats(0, 359.999, **finite))),
        heading_deg=draw(optional(st.floats(0, 359.999, **finite))),
        mag_var_deg=draw(optional(st.floats(-30, 30, **finite))),
        sigma_lat_m=draw(optional(st.floats(0.01, 999, **finite))),
        sigma_lon_m=draw(optional(st.floats(0.01, 999, **finite))),
        sigma_alt_m=draw(optional(st.floats(0.01, 999, **finite))),
    )


@settings(max_examples=300, deadline=None)
@given(fixes(), st.sampled_from(["GP", "GN"]))
def test_every_sentence_is_valid_short_and_accepted_by_pynmeagps(fix, talker):
    for sentence in encode_epoch(fix, talker=talker):
        assert len(sentence) <= MAX_SENTENCE_LEN
        assert sentence.startswith(b"$" + talker.encode()) and sentence.endswith(b"\r\n")
        body, checksum = sentence[1:-2].split(b"*")
        assert checksum == f"{nmea_checksum(body):02X}".encode()
        parsed = NMEAReader.parse(sentence, validate=VALCKSUM | VALMSGID)
        assert parsed.talker == talker


@settings(max_examples=200, deadline=None)
@given(fixes())
def test_our_reader_reads_back_what_we_send(fix):
    reader = NmeaReader()
    reader.feed(b"".join(encode_epoch(fix)))
    reader.flush()
    (back,) = reader.take_fixes()
    assert back.quality == fix.quality
    assert abs((back.utc - fix.utc).total_seconds()) <= 0.005
    if fix.quality == 0:  # no fix looks like no fix: no position, altitude, speed, 00 satellites
        assert back.lat_deg is None and back.lon_deg is None and back.alt_msl_m is None
        assert back.satellites == 0 and back.speed_mps is None and not back.has_fix
        assert back.rmc_status == "V"
        return
    assert back.lat_deg == pytest.approx(fix.lat_deg, abs=2e-6)  # >= 4 decimals of minutes
    assert back.lon_deg == pytest.approx(fix.lon_deg, abs=2e-6)
    assert back.satellites == (None if fix.satellites is None else min(fix.satellites, 99))
    if fix.speed_mps is not None:
        assert back.speed_mps == pytest.approx(fix.speed_mps, abs=1e-3)
    if fix.heading_deg is not None:  # 359.996 goes out as 0.00
        assert abs_angle_error(back.heading_deg, fix.heading_deg) <= 0.006
    assert back.rmc_status == "A"


def test_koganei_position_keeps_seven_decimals_of_minutes():
    fix = GpsFix(utc=dt.datetime(2026, 12, 13, tzinfo=dt.timezone.utc), lat_deg=35.7101234567,
                 lon_deg=139.5212345678, alt_msl_m=55.2, quality=1, satellites=9, hdop=0.9)
    gga = encode_epoch(fix, ["GGA"])[0]
    assert b",3542.6074074,N,13931.2740741,E," in gga


def test_rounded_minutes_carry_into_degrees():
    fix = GpsFix(utc=dt.datetime(2026, 12, 13, tzinfo=dt.timezone.utc), lat_deg=35.99999999999,
                 lon_deg=-0.000000000001, quality=1)
    gga = encode_epoch(fix, ["GGA"])[0]
    assert b",3600.0000000,N,00000.0000000,E," in gga  # not 3560.0000000


def test_sentence_set_is_validated_and_ordered_for_ardupilot():
    assert validate_sentence_set(["hdt", "RMC", "GGA"]) == ("GGA", "RMC", "HDT")
    with pytest.raises(ValueError, match="cannot emit"):
        validate_sentence_set(["GGA", "GLL"])
    assert SENTENCE_ORDER[:3] == ("GGA", "RMC", "VTG")


def test_sentences_without_their_data_are_left_out():
    fix = GpsFix(utc=dt.datetime(2026, 12, 13, tzinfo=dt.timezone.utc), lat_deg=35.7, lon_deg=139.5, quality=1)
    kinds = [s[3:6] for s in encode_epoch(fix)]
    assert kinds == [b"GGA", b"RMC", b"VTG", b"GSA"]  # no GST without sigmas, no HDT without heading


def test_a_void_rmc_epoch_is_resent_as_no_fix():
    reader = NmeaReader()
    reader.feed(frame_sentence("GPRMC,123519,V,4807.038,N,01131.000,E,0.0,0.0,230394,,,N"))
    reader.flush()
    (fix,) = reader.take_fixes()
    assert not fix.has_fix
    gga, rmc = encode_epoch(fix, ["GGA", "RMC"])
    assert gga.split(b",")[2:10] == [b"", b"", b"", b"", b"0", b"00", b"", b""]  # no position, 00 satellites
    assert rmc.split(b",")[2:9] == [b"V", b"", b"", b"", b"", b"", b""]


def test_quality_0_is_sent_as_a_receiver_without_a_fix_sends_it():
    """Issue 14 item 10: a fix of quality 0 that still has a position and 10 satellites (what
    ``edge nmea serve --quality 0`` built) goes out with the position blanked."""
    fix = GpsFix(utc=dt.datetime(2026, 12, 13, 1, 2, 3, tzinfo=dt.timezone.utc), lat_deg=35.71, lon_deg=139.52,
                 alt_msl_m=55.0, geoid_sep_m=36.7, quality=0, satellites=10, hdop=0.9, speed_mps=1.2,
                 course_deg=87.5, heading_deg=88.0, sigma_lat_m=2.0, sigma_lon_m=2.0, mag_var_deg=-7.6)
    sentences = {s[3:6]: s for s in encode_epoch(fix)}
    assert sentences[b"GGA"].startswith(b"$GNGGA,010203.00,,,,,0,00,0.90,,M,,M,,*")
    assert sentences[b"RMC"].startswith(b"$GNRMC,010203.00,V,,,,,,,131226,,,N*")
    assert sentences[b"VTG"].startswith(b"$GNVTG,,T,,M,,N,,K,N*")
    assert sentences[b"GSA"].split(b",")[2] == b"1"
    assert b"GST" not in sentences and b"HDT" in sentences     # a heading is not a position


def test_bearings_wrap_before_rounding_and_bad_coordinates_are_refused():
    base = dict(utc=dt.datetime(2026, 12, 13, tzinfo=dt.timezone.utc), quality=1, lat_deg=35.7, lon_deg=139.5)
    hdt = encode_epoch(GpsFix(**base, heading_deg=359.996), ["HDT"])[0]
    assert hdt.startswith(b"$GNHDT,0.00,T*")
    vtg = encode_epoch(GpsFix(**base, course_deg=-1e-20, speed_mps=1.0), ["VTG"])[0]
    assert vtg.startswith(b"$GNVTG,0.00,T,")
    from firmware_bridge.nmea.encode import EncodeError

    for bad in ({"lat_deg": 95.0}, {"lon_deg": -190.0}, {"lat_deg": float("inf")}):
        with pytest.raises(EncodeError):
            encode_epoch(GpsFix(**{**base, **bad}), ["GGA"])
