"""Epoch grouping and the fix each epoch yields."""

from __future__ import annotations

import datetime as dt

import pytest

from firmware_bridge.nmea.checksum import frame_sentence
from firmware_bridge.nmea.reader import NmeaReader

BU353 = [  # three epochs as the BU-353-S4 sends them: GGA, GSA, (GSV), RMC
    "GPGGA,030719.000,3747.0873,S,17518.8938,E,1,08,1.1,59.9,M,23.7,M,,0000",
    "GPGSA,A,3,17,28,06,01,30,20,26,13,,,,,1.8,1.1,1.5",
    "GPRMC,030719.000,A,3747.0873,S,17518.8938,E,0.69,181.39,311214,,,A",
    "GPGGA,030720.000,3747.0875,S,17518.8938,E,1,08,1.1,59.8,M,23.7,M,,0000",
    "GPGSA,A,3,17,28,06,01,30,20,26,13,,,,,1.8,1.1,1.5",
    "GPGSV,3,1,12,17,72,207,32,28,59,095,31,06,35,347,25,01,29,132,23",
    "GPGSV,3,2,12,30,23,011,29,20,17,069,20,26,09,293,23,13,07,304,10",
    "GPRMC,030720.000,A,3747.0875,S,17518.8938,E,1.15,181.39,311214,,,A",
    "GPGGA,030721.000,3747.0876,S,17518.8934,E,1,08,1.1,60.1,M,23.7,M,,0000",
    "GPGST,030721.000,1.2,3.0,2.0,12.0,2.5,2.1,4.0",
    "GPRMC,030721.000,A,3747.0876,S,17518.8934,E,0.89,181.39,311214,,,A",
]


def fixes_of(bodies, idle_s=None, stamps=None):
    reader = NmeaReader(idle_s=idle_s)
    for i, body in enumerate(bodies):
        reader.feed(frame_sentence(body), None if stamps is None else stamps[i])
    reader.flush()
    return reader.take_fixes(), reader


def test_one_fix_per_epoch_with_every_field():
    fixes, reader = fixes_of(BU353)
    assert len(fixes) == 3 and reader.stats.epochs == 3
    first = fixes[0]
    assert first.utc == dt.datetime(2014, 12, 31, 3, 7, 19, tzinfo=dt.timezone.utc)
    assert first.lat_deg == pytest.approx(-(37 + 47.0873 / 60))
    assert (first.quality, first.satellites, first.hdop, first.pdop, first.vdop, first.fix_type) == (
        1, 8, 1.1, 1.8, 1.5, 3)
    assert first.alt_msl_m == 59.9 and first.rmc_status == "A" and first.mode == "A"
    assert first.course_deg == 181.39 and first.speed_mps == pytest.approx(0.69 * 1852 / 3600)
    assert first.has_fix and first.sentence_types == ("GGA", "GSA", "RMC")
    assert fixes[1].satellites_in_view == 12
    assert (fixes[2].sigma_lat_m, fixes[2].sigma_lon_m, fixes[2].sigma_alt_m) == (2.5, 2.1, 4.0)
    assert fixes[2].semi_major_m == 3.0 and fixes[2].orientation_deg == 12.0


def test_gga_only_epochs_take_the_date_from_an_earlier_rmc_or_zda_and_roll_over_midnight():
    bodies = [
        "GPZDA,235959.00,31,12,2026,00,00",
        "GPGGA,235959.00,3542.6,N,13931.2,E,1,08,1.0,50,M,,M,,",
        "GPGGA,000000.00,3542.6,N,13931.2,E,1,08,1.0,50,M,,M,,",
    ]
    fixes, _ = fixes_of(bodies)
    assert fixes[0].utc == dt.datetime(2026, 12, 31, 23, 59, 59, tzinfo=dt.timezone.utc)
    assert fixes[1].utc == dt.datetime(2027, 1, 1, 0, 0, 0, tzinfo=dt.timezone.utc)


def test_without_any_date_the_time_of_day_is_still_reported():
    fixes, _ = fixes_of(["GPGGA,120000.00,3542.6,N,13931.2,E,1,08,1.0,50,M,,M,,"])
    assert fixes[0].utc is None and fixes[0].time_of_day == dt.time(12)


def test_repeated_gga_without_time_starts_a_new_epoch():
    fixes, _ = fixes_of(["GPGGA,,,,,,0,00,99.9,,M,,M,,", "GPGSA,A,1,,,,,,,,,,,,,99.9,99.9,99.9",
                         "GPGGA,,,,,,0,00,99.9,,M,,M,,"])
    assert len(fixes) == 2 and not fixes[0].has_fix and fixes[0].quality == 0


def test_an_idle_line_closes_an_epoch_on_live_streams():
    bodies = ["GPGGA,120000.00,3542.6,N,13931.2,E,1,08,1.0,50,M,,M,,", "GPHDT,10.0,T", "GPHDT,11.0,T"]
    fixes, _ = fixes_of(bodies, idle_s=0.3, stamps=[0.0, 0.1, 0.9])
    assert [f.heading_deg for f in fixes] == [10.0, 11.0]


def test_a_multi_system_epoch_stays_one_epoch_and_takes_the_combined_solution():
    bodies = [
        "GPGGA,120000.00,3542.6,N,13931.2,E,1,08,1.0,50,M,,M,,",
        "GLGGA,120000.00,3542.6,N,13931.2,E,1,02,3.0,50,M,,M,,",
        "GNRMC,120000.00,A,3542.6,N,13931.2,E,1.0,90.0,131226,,,A",
        "GPGGA,120001.00,3542.6,N,13931.2,E,1,09,1.0,50,M,,M,,",
        "GLGGA,120001.00,3542.6,N,13931.2,E,1,03,3.0,50,M,,M,,",
    ]
    fixes, _ = fixes_of(bodies)
    assert len(fixes) == 2
    assert fixes[0].satellites == 8 and fixes[0].speed_mps is not None and fixes[1].satellites == 9


def test_a_date_that_cannot_roll_over_does_not_raise():
    fixes, _ = fixes_of(["GPZDA,235959.00,31,12,9999,,", "GPGGA,000001.00,3542.6,N,13931.2,E,1,08,1.0,50,M,,M,,"])
    assert len(fixes) == 2 and fixes[1].utc is None
