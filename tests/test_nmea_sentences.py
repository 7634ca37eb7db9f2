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
