"""Issue 14 items 8-13, what edge sends an autopilot: the line budget, the receiver's time, one
altitude with its geoid separation, a track whose increments agree with its speed. The loop and
its publisher run for real (no vision stage: GPS epochs in, NMEA to a file and an output MCAP
out); gpsd and its client are in test_gpsd.py, the serial line in test_nmea_output.py."""

from __future__ import annotations

import datetime as dt
import logging
import math
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.geodesy import Datum, Plane, geodetic_to_local, local_to_geodetic
from edge.loop.config import LoopConfig
from edge.loop.events import GpsEpochEvent
from edge.loop.loop import Loop
from edge.loop.outputs import AltitudeFilter, OutputSession, PublishedTrack
from edge.loop.publisher import Publisher
from edge.loop.runtime import nmea_utc_of
from edge.session import format as fmt
from edge.session.reader import SessionReader
from firmware_bridge.nmea.encode import DEFAULT_SENTENCES, SENTENCE_ORDER, encode_sentence
from firmware_bridge.nmea.fix import GpsFix
from firmware_bridge.nmea.reader import NmeaReader
from firmware_bridge.nmea_out import budget
from firmware_bridge.nmea_out.clock import NmeaClock
from firmware_bridge.nmea_out.emitter import NmeaEmitter
from firmware_bridge.nmea_out.sinks import FileSink

ROOT = Path(__file__).resolve().parents[1]
DATUM = Datum(35.7101234, 139.5212345, 60.0)
RECEIVER_T0 = dt.datetime(2026, 12, 13, 8, 7, 0, tzinfo=dt.timezone.utc)
UTC = dt.timezone.utc


# -- item 8: the line budget -------------------------------------------------------------------

def test_the_shipped_config_of_the_issue_is_refused_and_the_fitting_set_named(tmp_path):
    """Six sentences at 5 Hz at 9600 baud (the old systemd/edge.toml): up to 1745 B/s on a line
    of 960 B/s. ``edge run --check`` refuses it, exit 2, in one line naming what fits."""
    old = (ROOT / "systemd" / "edge.toml").read_text()
    start = old.index("[output]")
    bad = old[:start] + ('[output]\nnmea = ["serial:/dev/ttyS1@9600"]\nrate_hz = 5.0\n'
                         'sentences = ["GGA", "RMC", "VTG", "GSA", "GST", "HDT"]\n')
    path = tmp_path / "edge.toml"
    path.write_text(bad)
    r = subprocess.run([sys.executable, "-m", "edge_cli.main", "run", "--check", "--config", str(path)],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert "need up to 1745 B/s" in r.stderr and "carries 960 B/s" in r.stderr
    assert "send at most GGA, RMC, HDT" in r.stderr


def test_the_shipped_config_and_the_defaults_fit_their_lines():
    from edge.loop.config import load_config
    from edge.loop.sinkspec import parse_sink_spec

    cfg = load_config(ROOT / "systemd" / "edge.toml")          # refused if it did not fit
    serial = [parse_sink_spec(s) for s in cfg.output.nmea if s.startswith("serial:")]
    assert serial and all(budget.check_config(cfg.output.sentences, s.baud, cfg.output.rate_hz) is None
                          for s in serial)
    assert budget.check_config(DEFAULT_SENTENCES, 115200, 10.0) is None
    assert budget.check_config(("GGA", "RMC", "HDT"), 9600, 5.0) is None      # ArduPilot's minimum with yaw
    assert budget.fitting_set(SENTENCE_ORDER, 9600, 5.0) == ("GGA", "RMC", "HDT")
    assert budget.fitting_set(SENTENCE_ORDER, 4800, 10.0) == ()


finite = dict(allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(st.floats(-89.9999999, 89.9999999, **finite), st.floats(-179.9999999, 179.9999999, **finite),
       st.floats(-999, 9999, **finite), st.floats(-107, 90, **finite), st.floats(0, 99, **finite),
       st.floats(0, 359.999, **finite), st.floats(0.01, 999, **finite), st.floats(-29.9, 29.9, **finite))
def test_no_sentence_is_longer_than_its_worst_case(lat, lon, alt, geoid, speed, course, sigma, var):
    fix = GpsFix(utc=RECEIVER_T0, lat_deg=lat, lon_deg=lon, alt_msl_m=alt, geoid_sep_m=geoid, quality=1,
                 satellites=12, hdop=99.99, pdop=99.99, vdop=99.99, speed_mps=speed, course_deg=course,
                 heading_deg=course, mag_var_deg=var, sigma_lat_m=sigma, sigma_lon_m=sigma, sigma_alt_m=sigma)
    for kind in SENTENCE_ORDER:
        assert len(encode_sentence(kind, fix)) <= budget.worst_case_bytes(kind)


# -- the loop and its publisher, driven by GPS epochs --------------------------------------------

class Drive:
    """The loop and its publisher as the runtime wires them (minus vision), a robot walking east at
    ``speed`` m/s, GPS epochs at 1 Hz (``gps(k)`` gives each epoch's position offset, altitude,
    geoid separation and UTC), output epochs at 5 Hz; the host clock says 1970 (no RTC)."""

    def __init__(self, tmp_path: Path, speed: float = 1.0):
        self.cfg = LoopConfig()
        self.cfg.output.sentences = list(SENTENCE_ORDER)
        self.plane = Plane(DATUM)
        self.path = tmp_path / "out.nmea"
        self.emitter = NmeaEmitter([FileSink(self.path)], sentences=SENTENCE_ORDER, rate_hz=5.0)
        self.clock = NmeaClock(lambda t: t)                 # host: seconds since 1970
        self.session = OutputSession(tmp_path / "out.mcap", {"generator": "test"}, self.plane)
        self.publisher = Publisher(self.cfg, self.plane, self.emitter,
                                   nmea_utc_of(self.clock, self.emitter, wall_clock_utc=True),
                                   lambda t: int(t * 1e9), self.session, 0.5, self.clock)
        self.loop = Loop(self.plane, self.cfg, sinks=(self.publisher,))
        self.speed = speed

    def run(self, seconds: float, gps, t0: float = 100.0, first_gps_s: float = 1.0) -> None:
        k = 0
        for i in range(int(seconds * 5)):
            t = t0 + 0.2 * (i + 1)
            while t0 + first_gps_s + k <= t:          # an epoch valid at its second, complete 0.4 s later
                tv = t0 + first_gps_s + k
                fix = gps(k, tv - t0)
                if fix is not None:
                    self.loop.handle(GpsEpochEvent(tv + 0.4, fix.__class__(**{**fix.__dict__, "t_mono": tv + 0.2})))
                k += 1
            self.loop.publish(t)
        self.publisher.close()

    def fix(self, k: int, elapsed: float, offset=(0.0, 0.0), alt=55.0, geoid=36.7, utc=None) -> GpsFix:
        lat, lon = local_to_geodetic(self.speed * elapsed + offset[0], offset[1], DATUM)
        return GpsFix(utc=utc or RECEIVER_T0 + dt.timedelta(seconds=k), lat_deg=float(lat), lon_deg=float(lon),
                      alt_msl_m=alt, geoid_sep_m=geoid, quality=1, satellites=9, hdop=0.9,
                      speed_mps=self.speed, course_deg=90.0, mag_var_deg=-7.6)

    def sent(self) -> list[GpsFix]:
        reader = NmeaReader()
        reader.feed(self.path.read_bytes())
        reader.flush()
        return reader.take_fixes()


# -- item 9: the receiver's time -------------------------------------------------------------------

def test_nmea_time_is_the_receivers_on_a_robot_whose_clock_says_1970(tmp_path, caplog):
    drive = Drive(tmp_path)
    with caplog.at_level(logging.WARNING):
        drive.run(12.0, lambda k, e: drive.fix(k, e), first_gps_s=2.0)
    sent = drive.sent()
    host = [f for f in sent if f.utc.year != 2026]       # 01-01-70: read back as 2070
    receiver = [f for f in sent if f.utc.year == 2026]
    assert host and len(host) + len(receiver) == len(sent)
    assert all(a.utc < b.utc for a, b in zip(receiver, receiver[1:]))
    # the first receiver epoch valid at t0 + 2 s: every later output epoch carries its time
    first = receiver[0].utc
    assert abs((first - RECEIVER_T0).total_seconds()) < 0.5
    steps = [(b.utc - a.utc).total_seconds() for a, b in zip(receiver, receiver[1:])]
    assert all(abs(s - 0.2) < 0.011 for s in steps)
    warnings = [r for r in caplog.records if "host clock" in r.getMessage()]
    assert len(warnings) == 1                                       # warned once
    time = drive.emitter.stats.time
    assert time["source"] == "receiver" and time["host_epochs"] == len(host) and time["receiver_samples"] >= 9
    status = [m.data for m in SessionReader(tmp_path / "out.mcap").messages([fmt.TOPIC_STATUS])]
    assert status[0]["time_source"] == "host" and status[-1]["time_source"] == "receiver"


def test_a_cold_receivers_default_date_without_a_fix_never_sets_the_clock(tmp_path):
    """Status V epochs of a receiver before its first fix carry its firmware's date (1980-01-06)."""
    drive = Drive(tmp_path)
    cold = dt.datetime(1980, 1, 6, tzinfo=dt.timezone.utc)

    def gps(k, elapsed):
        if k < 4:                                    # no fix yet: the firmware's default time
            return GpsFix(utc=cold + dt.timedelta(seconds=k), quality=0, satellites=0, rmc_status="V")
        return drive.fix(k, elapsed)

    drive.run(12.0, gps)
    sent = drive.sent()
    assert sent and not [f for f in sent if f.utc.year == 1980]
    assert sent[-1].utc.year == 2026 and drive.emitter.stats.time["source"] == "receiver"


def test_the_clock_is_smoothed_and_survives_an_outlier_but_follows_a_jump():
    clock = NmeaClock(lambda t: 0.0, smoothing=0.1, jump_s=1.0, confirm=3)
    assert clock.source == "host" and clock.utc(5.0).year == 1970 and clock.host_epochs == 1
    base = RECEIVER_T0.timestamp()
    for k, jitter in enumerate([0.0, 0.04, -0.03, 0.05, -0.02, 0.01] * 3):   # serial arrival jitter
        clock.observe(RECEIVER_T0 + dt.timedelta(seconds=k), 10.0 + k - jitter)
    assert abs(clock.unix_s(40.0) - (base + 30.0)) < 0.03
    clock.observe(RECEIVER_T0 + dt.timedelta(hours=1, seconds=18), 28.0)           # one wrong time
    assert abs(clock.unix_s(40.0) - (base + 30.0)) < 0.03 and clock.outliers == 1 and clock.jumps == 0
    for k in range(19, 22):                                                         # the receiver stepped
        clock.observe(RECEIVER_T0 + dt.timedelta(seconds=k + 2), 10.0 + k)
    assert clock.jumps == 1 and abs(clock.unix_s(40.0) - (base + 32.0)) < 0.01
    clock.observe(None, 50.0)                                                      # no date yet: nothing
    assert clock.samples == 22


# -- item 11: one altitude, with its geoid separation ---------------------------------------------

def test_one_filtered_altitude_in_gga_and_the_mcap_with_the_receivers_geoid_separation(tmp_path):
    drive = Drive(tmp_path)
    noisy = lambda k, e: drive.fix(k, e, alt=55.0 + (6.0 if k % 2 else -6.0))    # noqa: E731
    drive.run(30.0, noisy)
    sent = [f for f in drive.sent() if f.has_fix]
    assert len(sent) > 50
    assert all(f.geoid_sep_m == 36.7 for f in sent)
    assert all(math.isfinite(f.alt_msl_m + f.geoid_sep_m) for f in sent)          # ROS: alt + separation
    late = [f.alt_msl_m for f in sent[-50:]]
    assert max(late) - min(late) < 3.0 and abs(sum(late) / len(late) - 55.0) < 2.0   # not +-6 m
    reader = SessionReader(tmp_path / "out.mcap")
    mcap = [m.data.altitude for m in reader.messages([fmt.TOPIC_FUSED_FIX])]
    gga = [f.alt_msl_m for f in drive.sent() if f.has_fix]
    assert len(mcap) == len(gga) and max(abs(a - b) for a, b in zip(mcap, gga)) < 0.006


def test_the_altitude_filter_starts_at_the_datum_and_keeps_the_last_separation():
    alt = AltitudeFilter(60.0, tau_s=10.0, clip_m=2.0, default_geoid_sep_m=None)
    assert (alt.alt_m, alt.geoid_sep_m, alt.from_gps) == (60.0, None, False)
    alt.gps(0.0, 55.0, None)
    assert alt.alt_m == 55.0 and alt.geoid_sep_m is None
    alt.gps(1.0, 155.0, 36.7)                     # a 100 m jump moves it 2 m at most
    assert alt.alt_m == pytest.approx(57.0) and alt.geoid_sep_m == 36.7
    alt.gps(2.0, 55.0, None)                      # an epoch without a separation keeps the last one
    assert alt.geoid_sep_m == 36.7


# -- item 12: a track whose increments agree with its speed ----------------------------------------

def _disagreements(fixes, tolerance_mps=1.0):
    bad = 0
    for a, b in zip(fixes, fixes[1:]):
        dt_s = (b.utc - a.utc).total_seconds()
        e0, n0 = geodetic_to_local(a.lat_deg, a.lon_deg, DATUM)
        e1, n1 = geodetic_to_local(b.lat_deg, b.lon_deg, DATUM)
        step = math.hypot(float(e1 - e0), float(n1 - n0)) / dt_s
        bad += abs(step - 0.5 * (a.speed_mps + b.speed_mps)) > tolerance_mps
    return bad


def test_gps_corrections_are_slewed_and_a_reset_is_flagged_not_teleported_in_silence(tmp_path):
    """GPS epochs that wander +-1.5 m about the truth pull the filter by up to metres at each epoch:
    the published track follows at its speed; one 12 m jump (the filter reset onto it) is a
    flagged reset, the only epoch whose increment disagrees with the speed sent."""
    drive = Drive(tmp_path)

    def gps(k, e):
        if k >= 20:
            return drive.fix(k, e, offset=(0.0, 12.0))        # a lasting jump: the filter re-anchors
        return drive.fix(k, e, offset=(0.0, 1.5 if k % 2 else -1.5))

    drive.run(40.0, gps)
    fixes = [f for f in drive.sent() if f.has_fix]
    status = [m.data for m in SessionReader(tmp_path / "out.mcap").messages([fmt.TOPIC_STATUS])]
    resets = status[-1]["track_resets"]
    flagged = sum(bool(s.get("track_reset")) for s in status)
    assert flagged == resets == drive.emitter.stats.publisher["track_resets"]
    assert _disagreements(fixes) <= resets <= 3
    kept = [s for s in status if "track_gap_m" in s and not s["track_reset"]]
    assert kept and all(s["track_gap_m"] <= max(3.0, s["sigma_m"]) + 1e-3 for s in kept)
    assert any(s.get("track_reset") and s["track_gap_m"] > 9.0 for s in status)      # the jump, flagged
    last = fixes[-1]
    e, n = geodetic_to_local(last.lat_deg, last.lon_deg, DATUM)
    assert abs(float(n) - 12.0) < 2.0                          # it did get there


def State(t, east_m, north_m, heading_deg, speed_mps, sigma_m, initialised, resets=0):
    """A filter state as the loop publishes it (sigma m per axis)."""
    import numpy as np

    from edge.loop.loop import FusedState

    return FusedState(t, east_m, north_m, heading_deg, np.eye(2) * sigma_m ** 2, 2.0, speed_mps, "ok", "ok", "gps",
                      initialised, resets=resets)


def test_the_track_limits_each_step_to_the_speed_plus_the_slew():
    track = PublishedTrack(slew_mps=0.5, reset_m=3.0, reset_sigmas=1.0)
    out = []
    for i in range(60):
        t = 0.2 * i
        jump = 2.5 if i >= 20 else 0.0                # a 2.5 m correction at once (under the reset limit)
        s = State(t=t, east_m=1.0 * t, north_m=jump, heading_deg=90.0, speed_mps=1.0, sigma_m=1.0, initialised=True)
        out.append(track.follow(s))
    steps = [math.hypot(b.east_m - a.east_m, b.north_m - a.north_m) / 0.2 for a, b in zip(out, out[1:])]
    assert all(abs(v - 1.0) <= 0.5 + 1e-9 for v in steps) and track.resets == 0
    assert out[-1].gap_m < 1e-6                        # caught up within 5 s (2.5 m at 0.5 m/s)
    s = State(t=12.0, east_m=12.0, north_m=9.0, heading_deg=90.0, speed_mps=1.0, sigma_m=1.0, initialised=True)
    p = track.follow(s)
    assert p.reset and track.resets == 1 and (p.east_m, p.north_m) == (12.0, 9.0)


def test_a_filter_reset_moves_the_track_at_once_and_is_flagged():
    from edge.loop.outputs import PublishedTrack

    track = PublishedTrack(slew_mps=0.5, reset_m=3.0, reset_sigmas=1.0)
    track.follow(State(0.0, 0.0, 0.0, 90.0, 0.0, 1.0, True))
    p = track.follow(State(0.2, 0.0, 0.0, 90.0, 0.0, 1.0, True))
    assert not p.reset
    # a 2 m jump (under the 3 m reset limit) that the filter made by being placed again
    p = track.follow(State(0.4, 2.0, 0.0, 90.0, 0.0, 1.0, True, resets=1))
    assert p.reset and track.resets == 1 and (p.east_m, p.north_m) == (2.0, 0.0)
