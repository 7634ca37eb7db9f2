"""NMEA faults (issue 14, items 1, 2 and 6): the seeded NMEA fuzzer, and the poison the issue
found (half a position, a 400-digit speed) through the reader, the GPS adapter and the loop's
filter, which must stay finite."""

from __future__ import annotations

import datetime as dt
import math

import numpy as np
import pytest

from edge.adapters.gps import GpsAdapter
from edge.geodesy import Datum, local_to_geodetic
from edge.loop.config import GpsConfig, LoopConfig
from edge.loop.events import GgaEvent, GpsEpochEvent
from edge.loop.loop import Loop
from edge_tools.faults.nmea import fuzz
from firmware_bridge.nmea.checksum import frame_sentence, nmea_checksum
from firmware_bridge.nmea.fix import GpsFix
from firmware_bridge.nmea.reader import NmeaReader
from firmware_bridge.nmea.sentences import GGA

DATUM = Datum(35.71, 139.523, 60.0)
ISSUE_14_GGA = b"$GPGGA,123510,4807.038,N,,,1,08,0.9,545.4,M,46.9,M,,*27\r\n"
SPEED_400_DIGITS = frame_sentence("GPRMC,010010.00,A,3542.6000,N,13931.3800,E," + "9" * 400 + ",60.0,131226,,,A")


@pytest.mark.slow              # ten seconds of fuzzing: the whole suite's, not the quick pass's
def test_the_nmea_fuzzer_finds_no_crash_hang_or_wrong_accept():
    report = fuzz(seed=14, budget_s=10.0)
    assert report.clean, report.examples
    assert report.inputs > 300, report.to_json()


def test_an_even_length_digit_run_keeps_the_checksum_and_is_still_refused():
    body = "GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"
    poisoned = body.replace(",1,08,", ",1" + "7" * 400 + ",08,")  # quality 1777...7
    assert nmea_checksum(poisoned) == nmea_checksum(body)
    reader = NmeaReader()
    assert reader.feed(f"${poisoned}*{nmea_checksum(body):02X}\r\n".encode()) + reader.flush() == []
    assert reader.stats.malformed_by_reason == {"GGA.quality:out_of_range": 1}


def _dms(value: float, digits: int) -> str:
    d = int(abs(value))
    return f"{d:0{digits}d}{(abs(value) - d) * 60:09.6f}"


def nmea_drive(seconds: int) -> list[bytes]:
    """One chunk per 1 Hz epoch (GGA, RMC) of a robot moving at 1.2 m/s, heading 60 deg."""
    out = []
    for k in range(seconds):
        lat, lon = local_to_geodetic(1.2 * k * math.sin(math.radians(60)), 1.2 * k * math.cos(math.radians(60)), DATUM)
        hms = f"01{k // 60:02d}{k % 60:02d}.00"
        pos = f"{_dms(float(lat), 2)},N,{_dms(float(lon), 3)},E"
        out.append(frame_sentence(f"GPGGA,{hms},{pos},1,09,0.9,60.0,M,36.7,M,,")
                   + frame_sentence(f"GPRMC,{hms},A,{pos},2.333,60.0,131226,,,A"))
    return out


def test_the_issues_poison_through_the_reader_and_the_loop_leaves_the_filter_finite():
    chunks = nmea_drive(20)
    chunks[8] += ISSUE_14_GGA
    chunks[10] = chunks[10].split(b"$GPRMC")[0] + SPEED_400_DIGITS  # the epoch's RMC: a 400-digit speed
    loop = Loop(DATUM, LoopConfig())
    reader = NmeaReader(idle_s=0.5)
    for k, chunk in enumerate(chunks):
        t = k + 0.2
        for sentence in reader.feed(chunk, t):
            if isinstance(sentence, GGA):
                loop.handle(GgaEvent(t, sentence))
        for fix in reader.take_fixes():
            assert fix.has_fix and fix.lon_deg is not None
            loop.handle(GpsEpochEvent(t, fix))
        if loop.initialised:
            state = loop.filter.state_at(t + 0.5)
            assert np.all(np.isfinite(state.x)) and np.all(np.isfinite(state.p)), k
    assert reader.stats.malformed_by_reason == {"GGA.position:half_position": 1, "RMC.speed_mps:out_of_range": 1}
    assert loop.initialised and loop.counts["gps_epochs"] >= 18


def test_the_adapter_refuses_what_the_filter_cannot_use_and_counts_it():
    adapter = GpsAdapter(DATUM, GpsConfig())
    good = dict(utc=dt.datetime(2026, 12, 13, 1, tzinfo=dt.timezone.utc), lat_deg=35.71, lon_deg=139.523,
                alt_msl_m=60.0, quality=1, satellites=9, hdop=0.9, rmc_status="A", t_mono=1.0)
    bad = {"half_position": {"lon_deg": None}, "bad_alt_msl_m": {"alt_msl_m": math.inf},
           "bad_hdop": {"hdop": math.nan}, "bad_quality": {"quality": 99}, "bad_sigma_lat_m":
           {"sigma_lat_m": -1.0, "sigma_lon_m": 1.0}}
    for reason, change in bad.items():
        reading = adapter.reading(GpsFix(**{**good, **change}), 1.2)
        assert reading.refused == reason and reading.position is None and reading.epoch.fix_quality == 0
    reading = adapter.reading(GpsFix(**good, speed_mps=math.inf, course_deg=60.0), 1.2)
    assert reading.position is not None and reading.motion is None
    assert adapter.refused == {**{r: 1 for r in bad}, "bad_speed_mps": 1}
    assert adapter.reading(GpsFix(**good), 1.2).refused is None
