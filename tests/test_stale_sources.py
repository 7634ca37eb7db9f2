"""Stale sources become health states within a stated time (issue 14, item 3), through the loop's
own ``Loop.handle``/``publish`` (5 Hz output epochs, as the drivers publish): a compass whose data
stop after 20 s, a chip that never answered, frozen registers and impossible counts from the
register emulator through the real driver, a GPS that stops, a camera that stops."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from edge.compass.replay import replay_recording
from edge.loop.config import LoopConfig
from edge.loop.events import FrameEvent, GpsEpochEvent
from edge.loop.loop import Loop
from firmware_bridge.compass import Hmc5883l
from firmware_bridge.compass.emulator import EarthFieldModel, EmulatedBus, VirtualClock, force_counts, freeze
from firmware_bridge.compass.recording import CountsRecording
from tests.test_loop_core import DATUM, HEADING, compass, drive, gps_fix, seen, vision

OUTPUT_S = 0.2                 # the loop publishes at 5 Hz: a state is judged each epoch
COMPASS_STALE_S = LoopConfig().compass_health.stale_s
GPS_STALE_S = LoopConfig().health.timeout_s
CAMERA_STALE_S = LoopConfig().camera.stale_s


def standing_gps(t, rng):
    """A GPS epoch of a robot standing still (no course: the compass alone knows the heading)."""
    fix = gps_fix(t - 0.8, 10 + rng.normal(0, 1.0), -20 + rng.normal(0, 1.0))
    return GpsEpochEvent(t, dataclasses.replace(fix, speed_mps=0.0, course_deg=None))


def run(loop, seconds, rng, compass_on=lambda t: True, gps_on=lambda t: True, frames_on=None, start=0.0):
    """Compass 75 Hz, GPS 1 Hz (0.8 s late), frames 10 Hz where ``frames_on``; publishes at 5 Hz and
    returns the published states."""
    out = []
    for k in range(1, int(seconds * 75) + 1):
        t = start + k / 75
        if compass_on(t):
            loop.handle(compass(t, HEADING + rng.normal(0, 0.5), 46.0 + rng.normal(0, 0.2)))
        if k % 75 == 60 and gps_on(t):
            loop.handle(standing_gps(t, rng))
        if frames_on is not None and k % 8 == 0 and frames_on(t):
            loop.handle(FrameEvent(t, None))
        if k % 15 == 0:
            out.append(loop.publish(t))
    return out


def events(loop, sensor):
    return [e for e in loop.events if e.sensor == sensor]


def test_compass_data_stopping_after_20_s_is_stale_within_1_s_and_the_heading_sigma_grows():
    rng = np.random.default_rng(1)
    loop = Loop(DATUM, LoopConfig())
    states = run(loop, 60, rng, compass_on=lambda t: t <= 20.0 or t > 45.0)
    by_t = {round(s.t, 1): s for s in states}
    stale = events(loop, "compass")[0]
    assert stale.new == "stale" and "no compass reading for" in stale.reason
    assert 20.0 + COMPASS_STALE_S < stale.t <= 20.0 + COMPASS_STALE_S + OUTPUT_S
    assert all(s.compass_state == "stale" for s in states if stale.t <= s.t <= 45.0)
    assert by_t[20.0].heading_sigma_deg < 5.0 and by_t[40.0].heading_sigma_deg > 50.0
    assert loop.counts["compass_stale"] == 1
    back = events(loop, "compass")[1]          # data again at 45 s: trusted after recover_s of them
    assert back.new == "ok" and 45.0 + 2.0 <= back.t <= 45.0 + 2.1
    assert by_t[59.0].compass_state == "ok" and by_t[59.0].heading_sigma_deg < 5.0


def test_a_stale_compass_stops_the_hdt_sent_and_it_returns_with_the_compass():
    """The NMEA an autopilot takes its yaw from: no HDT once the heading is no longer known."""
    import datetime as dt

    from edge.loop.outputs import HDT_MAX_SIGMA_DEG, nmea_fix
    from firmware_bridge.nmea.encode import encode_epoch

    rng = np.random.default_rng(1)
    cfg = LoopConfig()
    loop = Loop(DATUM, cfg)
    states = run(loop, 60, rng, compass_on=lambda t: t <= 20.0 or t > 45.0)
    utc = dt.datetime(2026, 12, 15, tzinfo=dt.timezone.utc)

    def sends_hdt(s):
        epoch = encode_epoch(nmea_fix(s, DATUM, utc, cfg.output, cfg.gps.uere_m, None), cfg.output.sentences)
        return any(b"HDT," in sentence for sentence in epoch)

    assert "HDT" in cfg.output.sentences
    assert all(sends_hdt(s) for s in states if 7.0 <= s.t <= 20.0)     # placed at about 6 s
    silent = [s.t for s in states if 20.0 < s.t <= 47.0 and not sends_hdt(s)]
    assert silent and all(s.heading_sigma_deg > HDT_MAX_SIGMA_DEG for s in states if silent[0] <= s.t <= 45.0)
    assert silent[0] < 20.0 + 15.0                     # the heading's sigma passes 10 deg within seconds
    assert all(not sends_hdt(s) for s in states if silent[0] <= s.t <= 45.0)
    assert all(sends_hdt(s) for s in states if 50.0 <= s.t <= 60.0)


def test_a_compass_that_never_gave_a_reading_is_absent_never_ok():
    rng = np.random.default_rng(2)
    clock = VirtualClock()
    driver = Hmc5883l(EmulatedBus([], clock), clock=clock, sleep=clock.sleep)   # no chip on the bus
    assert driver.start() is False and driver.read() is None
    loop = Loop(DATUM, LoopConfig())
    states = run(loop, 10, rng, compass_on=lambda t: False)
    assert loop.compass_health.readings == 0
    absent = events(loop, "compass")
    assert [e.new for e in absent] == ["absent"] and "no compass reading in the" in absent[0].reason
    start = states[0].t                              # the loop's first event here: its first output epoch
    assert start + COMPASS_STALE_S < absent[0].t <= start + COMPASS_STALE_S + OUTPUT_S
    assert all(s.compass_state == "absent" for s in states if s.t >= absent[0].t)
    assert loop.counts["compass_absent"] == 1


def _replayed(chip_faults):
    """The issue's 1,531 samples (75 Hz) through the HMC5883L emulator and the real driver, as
    ``edge replay`` turns them into the loop's compass events."""
    model = EarthFieldModel(lambda t: 90.0 + 0.5 * np.sin(t), noise_ga=0.001, seed=5)
    t = np.arange(1531) / 75.0
    rec = CountsRecording(t, np.rint(np.array([model.field_at(x) for x in t]) * 1090).astype(int), 1090.0)
    rep = replay_recording(rec, "hmc5883l", chip_faults=chip_faults)
    field = np.linalg.norm(np.array([r.gauss for r in rep.readings]), axis=1) * 100.0
    return rep, [(r.t, float(h), float(f)) for r, h, f in zip(rep.readings, rep.heading_mag_deg, field)]


def _feed(loop, samples, seconds, rng):
    from edge.adapters.compass import CompassSample
    from edge.loop.events import CompassEvent

    out, i = [], 0
    for k in range(1, int(seconds * 5) + 1):
        t = k * OUTPUT_S
        while i < len(samples) and samples[i][0] <= t:
            loop.handle(CompassEvent(CompassSample(*samples[i])))
            i += 1
        if k % 5 == 4:
            loop.handle(standing_gps(t, rng))
        out.append(loop.publish(t))
    return out


def test_frozen_registers_1149_of_1531_are_flagged_and_left_out():
    onset = (1531 - 1149) / 75.0
    rep, samples = _replayed((freeze(onset),))
    assert rep.summary()["health"]["state"] == "frozen"
    loop = Loop(DATUM, LoopConfig())
    states = _feed(loop, samples, 20.0, np.random.default_rng(3))
    frozen = events(loop, "compass")[0]
    assert frozen.new == "frozen" and "identical readings" in frozen.reason
    assert onset < frozen.t <= onset + (LoopConfig().compass_health.frozen_samples + 2) / 75.0
    assert all(s.compass_state == "frozen" for s in states if s.t > frozen.t)
    assert loop.counts["compass_frozen"] == 1 and loop.counts["compass_left_out"] > 100
    assert loop.last_compass_magnetic is None       # vision is not offered a frozen heading


def test_counts_of_32767_are_refused_and_the_compass_goes_stale():
    rep, samples = _replayed((force_counts(x=32767, t0=10.0),))
    s = rep.summary()
    assert s["refused"] == {"x = 32767, outside the HMC5883L's -2048..2047": s["overflow_samples"]}
    assert s["overflow_samples"] >= 750 and s["health"]["state"] == "invalid"
    assert max(t for t, *_ in samples) < 10.0        # nothing impossible reaches the loop
    loop = Loop(DATUM, LoopConfig())
    _feed(loop, samples, 20.0, np.random.default_rng(4))
    stale = events(loop, "compass")[0]
    assert stale.new == "stale" and 10.0 + COMPASS_STALE_S - 0.02 < stale.t <= 10.0 + COMPASS_STALE_S + OUTPUT_S


def test_gps_stopping_is_lost_within_its_timeout_and_trusted_again_when_it_returns():
    rng = np.random.default_rng(5)
    loop = Loop(DATUM, LoopConfig())
    run(loop, 40, rng, gps_on=lambda t: t < 20.0 or t > 28.0)
    last_epoch = max(k + 60 / 75 for k in range(20) if k + 60 / 75 < 20.0)
    lost = [e for e in events(loop, "gps") if e.new == "lost"][-1]
    assert "no GPS epoch for" in lost.reason
    assert last_epoch + GPS_STALE_S < lost.t <= last_epoch + GPS_STALE_S + OUTPUT_S
    assert loop.counts["gps_silent"] == 1
    assert events(loop, "gps")[-1].new == "ok" and loop.state(40.0).gps_state == "ok"


def test_a_camera_that_stops_is_stale_within_2_s_and_ok_when_frames_return():
    rng = np.random.default_rng(6)
    cfg = LoopConfig()
    cfg.camera.source = "/dev/video0"
    loop = Loop(DATUM, cfg)
    states = run(loop, 30, rng, frames_on=lambda t: t < 10.0 or t > 20.0)
    cam = events(loop, "camera")
    assert [e.new for e in cam] == ["stale", "ok"] and "no camera frame for" in cam[0].reason
    last_frame = max(k / 75 for k in range(8, 750, 8) if k / 75 < 10.0)
    assert last_frame + CAMERA_STALE_S < cam[0].t <= last_frame + CAMERA_STALE_S + OUTPUT_S
    assert cam[1].t == pytest.approx(20.0, abs=0.11)
    assert {s.camera_state for s in states if 12.5 < s.t < 20.0} == {"stale"}
    assert loop.counts["camera_stale"] == 1 and states[-1].camera_state == "ok"


def test_a_configured_camera_without_frames_is_absent_and_none_configured_is_unwatched():
    rng = np.random.default_rng(7)
    cfg = LoopConfig()
    cfg.camera.source = "/dev/video0"
    loop = Loop(DATUM, cfg)
    run(loop, 5, rng, frames_on=lambda t: False)
    assert [e.new for e in events(loop, "camera")] == []    # no frames reported: vision's first result
    run(loop, 8, rng, frames_on=lambda t: False, start=5.0)    # may take the models' warm-up (10 s)
    assert [e.new for e in events(loop, "camera")] == ["absent"]
    loop = Loop(DATUM, LoopConfig())
    states = run(loop, 5, rng)
    assert not events(loop, "camera") and {s.camera_state for s in states} == {"unwatched"}


def test_vision_results_alone_keep_the_camera_watched():
    """A driver that reports no frames (replay today): vision's results are the sign of life."""
    rng = np.random.default_rng(8)
    loop = Loop(DATUM, LoopConfig())
    for k in range(1, 20 * 75 + 1):
        t = k / 75
        loop.handle(compass(t, HEADING + rng.normal(0, 0.5), 46.0 + rng.normal(0, 0.2)))
        if k % 25 == 0 and t < 10.0:
            loop.handle(seen(t - 0.1, vision(t - 0.1, rng), 0.1))
        if k % 15 == 0:
            loop.publish(t)
    cam = events(loop, "camera")
    assert [e.new for e in cam] == ["stale"] and "vision result" in cam[0].reason
    assert 9.9 + CAMERA_STALE_S - 0.35 < cam[0].t <= 9.9 + CAMERA_STALE_S + OUTPUT_S


def test_healthy_sources_raise_no_stale_state():
    rng = np.random.default_rng(9)
    loop = Loop(DATUM, LoopConfig())
    trace = drive(loop, 40, rng)
    assert {c for *_, c, _ in trace} == {"ok"}
    assert not [e for e in loop.events if e.sensor in ("compass", "camera")]
    assert not {k for k in loop.counts if k.endswith(("_stale", "_absent", "_frozen", "_silent"))}
