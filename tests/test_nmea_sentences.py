"""Typed records: every field named, in SI units, empty fields as None."""

from __future__ import annotations

import datetime as dt

import pytest

from firmware_bridge.nmea.checksum import frame_sentence
from firmware_bridge.nmea.reader import NmeaReader
from firmware_bridge.nmea.sentences import GGA, GSA, GST, GSV, HDT, RMC, VTG, ZDA, KNOT_MPS, Unparsed


def parse(body: str):
    reader = NmeaReader()
    out = reader.feed(frame_sentence(body)) + reader.flush()
    assert len(out) == 1, reader.stats.to_json()
    return out[0]


def test_gga():
    s = parse("GPGGA,030719.000,3747.0873,S,17518.8938,E,1,08,1.1,59.9,M,23.7,M,,0000")
    assert isinstance(s, GGA) and s.talker == "GP"
    assert s.time == dt.time(3, 7, 19)
    assert s.lat_deg == pytest.approx(-(37 + 47.0873 / 60))
    assert s.lon_deg == pytest.approx(175 + 18.8938 / 60)
    assert (s.quality, s.satellites, s.hdop, s.alt_msl_m, s.geoid_sep_m) == (1, 8, 1.1, 59.9, 23.7)
    assert s.dgps_age_s is None and s.dgps_station == "0000"


def test_gga_without_fix_keeps_its_quality_and_drops_placeholder_coordinates():
    s = parse("GPGGA,071733.929,8960.0000,N,00000.0000,E,0,00,,,M,,M,,")
    assert s.quality == 0 and s.lat_deg is None and s.hdop is None


def test_rmc_with_speed_in_metres_per_second_and_signed_variation():
    s = parse("GPRMC,132820.60,A,4134.49821229,N,09345.03351845,W,3.252,92.308,180320,11.5985,W,D")
    assert isinstance(s, RMC)
    assert s.status == "A" and s.mode == "D"
    assert s.date == dt.date(2020, 3, 18) and s.time == dt.time(13, 28, 20, 600000)
    assert s.lon_deg == pytest.approx(-(93 + 45.03351845 / 60), abs=1e-12)
    assert s.speed_mps == pytest.approx(3.252 * KNOT_MPS)
    assert s.course_deg == 92.308 and s.mag_var_deg == -11.5985


def test_rmc_two_digit_years():
    assert parse("GPRMC,000231.42,A,4829.0005,N,00022.0016,E,0.16,212.28,220899,,,A").date.year == 1999
    assert parse("GPRMC,000231.42,A,4829.0005,N,00022.0016,E,0.16,212.28,220826,,,A").date.year == 2026


def test_void_rmc_and_empty_fields():
    s = parse("GPRMC,,V,,,,,,,,,,N")
    assert s.status == "V" and s.lat_deg is None and s.speed_mps is None and s.date is None


def test_gsa_with_nmea41_system_id():
    s = parse("GNGSA,A,3,20,10,23,,,,,,,,,,12.55,8.68,9.07,1")
    assert isinstance(s, GSA)
    assert s.fix_type == 3 and s.prns == (20, 10, 23)
    assert (s.pdop, s.hdop, s.vdop, s.system_id) == (12.55, 8.68, 9.07, 1)


def test_gsv_blocks_and_signal_id():
    s = parse("GPGSV,3,1,12,17,72,207,32,28,59,095,31,06,35,347,25,01,29,132,")
    assert isinstance(s, GSV) and (s.total_messages, s.message_number, s.satellites_in_view) == (3, 1, 12)
    assert s.satellites[0].prn == 17 and s.satellites[0].elevation_deg == 72 and s.satellites[3].snr_dbhz is None
    s = parse("GPGSV,1,1,04,10,29,284,30,20,17,247,36,23,24,247,38,28,10,049,07,1")
    assert s.signal_id == "1" and len(s.satellites) == 4


def test_vtg_modern_and_legacy():
    s = parse("GNVTG,87.50,T,95.10,M,2.333,N,4.320,K,A")
    assert isinstance(s, VTG) and s.course_deg == 87.5 and s.course_mag_deg == 95.1
    assert s.speed_mps == pytest.approx(2.333 * KNOT_MPS) and s.mode == "A"
    s = parse("GPVTG,054.7,034.4,005.5,010.2")
    assert s.course_deg == 54.7 and s.speed_mps == pytest.approx(5.5 * KNOT_MPS)


def test_gst_hdt_zda():
    s = parse("GPGST,172814.0,0.006,0.023,0.020,273.6,0.023,0.020,0.031")
    assert isinstance(s, GST) and (s.sigma_lat_m, s.sigma_lon_m, s.sigma_alt_m) == (0.023, 0.020, 0.031)
    assert s.orientation_deg == 273.6 and s.rms_m == 0.006
    h = parse("GNHDT,88.10,T")
    assert isinstance(h, HDT) and h.heading_deg == 88.1
    z = parse("GPZDA,222449.00,25,10,2010,+00,00")
    assert isinstance(z, ZDA) and z.date == dt.date(2010, 10, 25) and z.time == dt.time(22, 24, 49)


def test_unknown_and_proprietary_types_are_kept_raw():
    s = parse("GPGLL,4916.45,N,12311.12,W,225444,A")
    assert isinstance(s, Unparsed) and s.kind == "GLL" and s.fields[0] == "4916.45"
    p = parse("PUBX,00,081350.00")
    assert isinstance(p, Unparsed) and p.kind == "PUBX" and p.talker == "P"


@pytest.mark.parametrize(
    "body",
    [
        "GPGGA,|19322|1.00,3542.6,N,13931.2,E,1,08,1.0,50,M,,M,,",  # garbled time
        "GPRMC,000231.099,A,4829.0005,N,00022.0015,E,0.15,212.28,2208-1,,,A",  # garbled date
        "GNRMC,121614.00,A,5327.04173,N,00214.41,W,X.138,,060921,,,A",  # garbled speed
        "GPGGA,030719.000,3747.0873,Q,17518.8938,E,1,08,1.1,59.9,M,23.7,M,,",  # bad hemisphere
        "GPRMC,030719.000,A,9547.0873,N,17518.8938,E,0.69,181.39,311214,,,A",  # latitude > 90
        "GPGGA,030719.000,3747.0873,S,17518.8938,E,1_0,08,1.1,59.9,M,23.7,M,,",  # python-only literal
        "GPGGA,030719.000,3747.0873,S,17518.8938,E,1,08,nan,59.9,M,23.7,M,,",  # not a number
        "GPGGA,030719.000,3747.0873,S,17518.8938,E,1,08,1.1,1e1,M,23.7,M,,",  # exponent
    ],
)
def test_garbled_fields_behind_a_valid_checksum_are_rejected_as_malformed(body):
    reader = NmeaReader()
    assert reader.feed(frame_sentence(body)) + reader.flush() == []
    assert reader.stats.rejected == {"malformed": 1}
    assert sum(reader.stats.malformed_by_type.values()) == 1


# -- issue 14: plausibility of every field behind a valid checksum ------------------------

ISSUE_14_GGA = b"$GPGGA,123510,4807.038,N,,,1,08,0.9,545.4,M,46.9,M,,*27\r\n"  # empty longitude


def refused(body: str) -> NmeaReader:
    reader = NmeaReader()
    out = reader.feed(frame_sentence(body)) + reader.flush()
    assert out == [], out
    assert reader.stats.rejected == {"malformed": 1}
    assert not [f for f in reader.take_fixes() if f.has_fix]
    return reader


def test_the_issues_gga_with_an_empty_longitude_is_refused_as_half_a_position():
    reader = NmeaReader()
    assert reader.feed(ISSUE_14_GGA) + reader.flush() == []
    assert reader.stats.rejected == {"malformed": 1}
    assert reader.stats.malformed_by_reason == {"GGA.position:half_position": 1}
    assert reader.take_fixes() == []


def test_half_a_position_in_a_sentence_without_a_fix_is_no_position():
    s = parse("GPGGA,123510,4807.038,N,,,0,00,,,M,,M,,")
    assert s.quality == 0 and s.lat_deg is None and s.lon_deg is None
    s = parse("GPRMC,123510,V,,,01131.000,E,,,230394,,")
    assert s.status == "V" and s.lat_deg is None and s.lon_deg is None
    refused("GPRMC,123510,A,,,01131.000,E,0.1,10.0,230394,,")


DIGITS_400 = "9" * 400
GGA_OK = "GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"
RMC_OK = "GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W"
VTG_OK = "GPVTG,054.7,T,034.4,M,005.5,N,010.2,K,A"
GSA_OK = "GPGSA,A,3,04,05,,,,,,,,,,,2.5,1.3,2.1"
GSV_OK = "GPGSV,3,1,12,17,72,207,32"
GST_OK = "GPGST,172814.0,0.006,0.023,0.020,273.6,0.023,0.020,0.031"
ZDA_OK = "GPZDA,222449.00,25,10,2010,+00,00"


def put(body: str, field: int, value: str) -> str:
    """``body`` with its field ``field`` (the address is field 0) replaced by ``value``."""
    fields = body.split(",")
    fields[field] = value
    return ",".join(fields)


@pytest.mark.parametrize(
    "body, reason",
    [
        (put(RMC_OK, 7, DIGITS_400), "RMC.speed_mps"),
        (put(RMC_OK, 7, "-22.4"), "RMC.speed_mps"),
        (put(RMC_OK, 7, "400.0"), "RMC.speed_mps"),
        (put(RMC_OK, 8, "720.0"), "RMC.course_deg"),
        (put(RMC_OK, 8, "-1.0"), "RMC.course_deg"),
        (put(RMC_OK, 9, "320394"), "RMC.date"),
        (put(RMC_OK, 10, "270.0"), "RMC.mag_var_deg"),
        (put(VTG_OK, 5, DIGITS_400), "VTG.speed_mps"),
        (put(put(VTG_OK, 5, ""), 7, DIGITS_400), "VTG.speed_kmh"),
        (put(VTG_OK, 1, "720.0"), "VTG.course_deg"),
        (put(GGA_OK, 1, "246519"), "GGA.time"),
        (put(GGA_OK, 2, "9107.038"), "GGA.lat_deg"),
        (put(GGA_OK, 2, "4860.500"), "GGA.lat_deg"),  # minutes 60.5
        (put(GGA_OK, 4, "18031.000"), "GGA.lon_deg"),
        (put(GGA_OK, 4, "0" * 400 + "1131.000"), "GGA.lon_deg"),
        (put(GGA_OK, 6, "99"), "GGA.quality"),
        (put(GGA_OK, 6, "9"), "GGA.quality"),
        (put(GGA_OK, 6, "-1"), "GGA.quality"),
        (put(GGA_OK, 7, "-5"), "GGA.satellites"),
        (put(GGA_OK, 7, "100"), "GGA.satellites"),
        (put(GGA_OK, 8, DIGITS_400), "GGA.hdop"),
        (put(GGA_OK, 8, "-0.9"), "GGA.hdop"),
        (put(GGA_OK, 8, "100.0"), "GGA.hdop"),
        (put(GGA_OK, 9, DIGITS_400), "GGA.alt_msl_m"),
        (put(GGA_OK, 9, "-" + DIGITS_400), "GGA.alt_msl_m"),
        (put(GGA_OK, 9, "25000.0"), "GGA.alt_msl_m"),
        (put(GGA_OK, 11, "460.9"), "GGA.geoid_sep_m"),
        (put(GGA_OK, 13, "-3.0"), "GGA.dgps_age_s"),
        (put(GSA_OK, 2, "4"), "GSA.fix_type"),
        (put(GSA_OK, 3, "-4"), "GSA.prns"),
        (put(GSA_OK, 17, DIGITS_400), "GSA.vdop"),
        (put(GSV_OK, 2, "4"), "GSV.message_number"),  # message 4 of 3
        (put(GSV_OK, 5, "95"), "GSV.elevation_deg"),
        (put(GSV_OK, 6, "400"), "GSV.azimuth_deg"),
        (put(GSV_OK, 7, "132"), "GSV.snr_dbhz"),
        (put(GST_OK, 6, "-0.023"), "GST.sigma_lat_m"),
        (put(GST_OK, 7, DIGITS_400), "GST.sigma_lon_m"),
        (put(GST_OK, 5, "999.0"), "GST.orientation_deg"),
        ("GPHDT,361.0,T", "HDT.heading_deg"),
        (put(ZDA_OK, 5, "+25"), "ZDA.zone_hours"),
        (put(ZDA_OK, 3, "13"), "ZDA.month"),
    ],
)
def test_absurd_numbers_behind_a_valid_checksum_are_refused_and_named(body, reason):
    reader = refused(body)
    assert list(reader.stats.malformed_by_reason) == [f"{reason}:out_of_range"]


@pytest.mark.parametrize(
    "body, field",
    [
        ("GPRMC,113938.50,A,3842.86006889,N,11705.43645510,W,0.011,46.405,231122,999.9000,E,D", "mag_var_deg"),
        ("GPGGA,123519,4807.038,N,01131.000,E,1,08,0.00,545.4,M,46.9,M,,", "hdop"),
        ("GNGSA,A,3,27,9,20,5,4,30,8,7,14,,,,0.00,0.00,0.00", "pdop"),
    ],
)
def test_a_receivers_placeholder_is_an_absent_field(body, field):
    assert getattr(parse(body), field) is None  # cat-ms352's 999.9 variation, jl-micro-jlt's 0.00 DOPs


def test_360_degrees_is_north_and_the_limits_themselves_are_accepted():
    s = parse("GPRMC,123519,A,9000.000,N,18000.000,W,291.5,360.0,230394,180.0,E")
    assert (s.lat_deg, s.lon_deg, s.course_deg, s.mag_var_deg) == (90.0, -180.0, 0.0, 180.0)
    g = parse("GNGGA,123519,4807.038,N,01131.000,E,8,99,99.99,-1000.0,M,-120.0,M,3600,1023")
    assert (g.quality, g.satellites, g.hdop, g.alt_msl_m, g.geoid_sep_m) == (8, 99, 99.99, -1000.0, -120.0)


def test_a_fix_is_never_claimed_without_both_finite_coordinates():
    from firmware_bridge.nmea.fix import GpsFix

    assert not GpsFix(quality=1, lat_deg=48.1).has_fix
    assert not GpsFix(quality=1, lon_deg=11.5).has_fix
    assert not GpsFix(quality=1, lat_deg=float("nan"), lon_deg=11.5).has_fix
    assert not GpsFix(rmc_status="A", lat_deg=48.1, lon_deg=float("inf")).has_fix
    assert not GpsFix(quality=1, lat_deg=91.0, lon_deg=11.5).has_fix
    assert GpsFix(quality=1, lat_deg=48.1, lon_deg=11.5).has_fix
