"""The loop on synthetic drives, fed typed events through ``Loop.handle``: GPS jumps flagged and
left out, outages ridden on vision, a disturbed compass left out, a lost filter moved back onto
vision, an early GGA."""

from __future__ import annotations

import datetime as dt
import math

import numpy as np
import pytest

from edge.adapters.compass import CompassSample
from edge.angles import magnetic_from_true_deg
from edge.geodesy import Datum, local_to_geodetic
from edge.localization.suite import Estimate
from edge.loop.config import LoopConfig
from edge.loop.events import CompassEvent, GgaEvent, GpsEpochEvent, OdometryEvent, VisionEvent
from edge.loop.loop import Loop
from edge.loop.vision import VisionResult
from firmware_bridge.nmea.fix import GpsFix

DATUM = Datum(35.71, 139.523, 60.0)
PLACE_SUPPORT = 60          # a frame's place match: inliers behind a vision fix
HEADING, SPEED = 60.0, 1.2
T0 = dt.datetime(2026, 12, 13, 1, 0, tzinfo=dt.timezone.utc)


def truth(t):
    h = math.radians(HEADING)
    return 10 + SPEED * t * math.sin(h), -20 + SPEED * t * math.cos(h)


def gps_fix(t, e, n, hdop=0.95, sats=9, quality=1, datum=DATUM):
    lat, lon = local_to_geodetic(e, n, datum)
    return GpsFix(utc=T0 + dt.timedelta(seconds=t), lat_deg=float(lat), lon_deg=float(lon), alt_msl_m=60.0,
                  quality=quality, satellites=sats, hdop=hdop, rmc_status="A", speed_mps=SPEED, course_deg=HEADING,
                  t_mono=t + 0.2)


def vision(t, rng, sigma=1.0, offset=(0.0, 0.0)):
    e, n = truth(t)
    e, n = e + offset[0] + rng.normal(0, sigma), n + offset[1] + rng.normal(0, sigma)
    return Estimate("landmarks", 0.0, 0.0, 0.0, e, n, HEADING + rng.normal(0, 1.0), sigma, 1.5, "landmarks",
                    support=PLACE_SUPPORT)


def compass(t, true_deg, field_ut):
    decl = LoopConfig().compass.declination_deg
    return CompassEvent(CompassSample(t, float(magnetic_from_true_deg(true_deg, decl)), field_ut))


def seen(t_frame, estimate, latency=0.05):
    return VisionEvent(t_frame + latency, VisionResult(t_frame, latency, {"landmarks": estimate}, None))


def drive(core, seconds, rng, gps_error=None, gps_kw=None, vision_on=True, field=None, start=0.0, gps_datum=DATUM,
          odometry=False, vision_offset=None):
    """Feeds the core as the loop does (compass 75 Hz, GPS 1 Hz arriving 0.8 s late, vision 3 Hz,
    visual odometry at 9.4 Hz where asked: True, or a function of t; vision likewise, off by
    ``vision_offset(t)`` (m, a look-alike place) where given); returns [(t, fused error m, gps state)] at 5 Hz."""
    bias = rng.normal(0, 3.0, 2)
    out = []
    steps = int(seconds * 75)
    for k in range(1, steps + 1):
        t = start + k / 75
        core.handle(compass(t, HEADING + rng.normal(0, 0.5), field(t) if field else 46.0 + rng.normal(0, 0.2)))
        if (odometry(t) if callable(odometry) else odometry) and k % 8 == 0:
            core.handle(_odometry(t - 8 / 75, t, SPEED + rng.normal(0, 0.05)))
        if k % 25 == 0 and (vision_on(t) if callable(vision_on) else vision_on):    # 3 Hz, 0.1 s of latency
            off = vision_offset(t - 0.1) if vision_offset else None
            core.handle(seen(t - 0.1, vision(t - 0.1, rng, offset=off or (0.0, 0.0)), 0.1))
        if k % 75 == 60:                                     # 1 Hz, complete 0.8 s after its time
            tv = t - 0.8
            extra = gps_error(tv) if gps_error else None
            if extra is not False:
                bias = 0.98 * bias + rng.normal(0, 0.5, 2)
                e, n = truth(tv)
                dx = (0.0, 0.0) if extra is None else extra
                core.handle(GpsEpochEvent(t, gps_fix(tv, e + bias[0] + dx[0] + rng.normal(0, 1.0),
                                                     n + bias[1] + dx[1] + rng.normal(0, 1.0),
                                                     **(gps_kw(tv) if gps_kw else {}), datum=gps_datum)))
        if k % 15 == 0:
            s = core.publish(t)
            e, n = truth(t)
            out.append((t, math.hypot(s.east_m - e, s.north_m - n), s.gps_state, s.compass_state, s.mode))
    return out


def test_a_hidden_gps_jump_is_flagged_within_2_s_and_left_out():
    for seed in range(3):
        rng = np.random.default_rng(seed)
        core = Loop(DATUM, LoopConfig())
        trace = drive(core, 90, rng, gps_error=lambda t: (12.0, 8.0) if 40 <= t < 60 else None)
        flagged = [t for t, _, g, _, _ in trace if 40 <= t and g != "ok"]
        assert flagged and flagged[0] - 40 <= 2.0, flagged[:3]   # onset, + the fix's arrival
        during = [d for t, d, *_ in trace if 40 <= t < 60]
        assert max(during) < 4.0
        assert trace[-1][2] == "ok"                     # trusted again after seconds of good fixes
        reasons = [e.reason for e in core.events if e.sensor == "gps" and e.new != "ok"]
        assert any("inconsistent" in r or "vision" in r for r in reasons)


def test_a_revealed_degradation_is_degraded_at_once():
    rng = np.random.default_rng(4)
    core = Loop(DATUM, LoopConfig())
    drive(core, 30, rng, gps_kw=lambda t: {"hdop": 6.0, "sats": 4} if t >= 20 else {})
    ev = [e for e in core.events if e.sensor == "gps" and e.new == "degraded"]
    # stamped when the loop could know it: the fix valid at 20 s arrived 0.8 s later
    assert ev and ev[0].t == pytest.approx(20.8, abs=0.1) and "HDOP" in ev[0].reason


def test_an_outage_is_lost_and_vision_leads():
    rng = np.random.default_rng(5)
    core = Loop(DATUM, LoopConfig())
    trace = drive(core, 120, rng, gps_error=lambda t: False if t >= 30 else None)
    late = [row for row in trace if row[0] > 35]
    assert all(g == "lost" for _, _, g, _, _ in late)
    assert all(m == "vision" for *_, m in late)
    assert np.mean([d for _, d, *_ in late]) < 1.5
    lost = [e for e in core.events if e.sensor == "gps" and e.new == "lost"]
    # the last fix arrived at 29.8 s: lost once 2 s have passed without a newer one (5 Hz ticks)
    assert lost[-1].t == pytest.approx(29.8 + 2.0, abs=0.25) and "no GPS epoch" in lost[-1].reason


def test_a_disturbed_compass_is_left_out_and_trusted_again():
    rng = np.random.default_rng(6)
    core = Loop(DATUM, LoopConfig())
    trace = drive(core, 40, rng, field=lambda t: 60.0 if 20 <= t < 25 else 46.0)
    states = {round(t): c for t, _, _, c, _ in trace}
    assert states[22] == "disturbed" and states[38] == "ok"
    assert core.counts["compass_left_out"] > 0


def test_a_lost_filter_is_moved_back_onto_vision():
    rng = np.random.default_rng(7)
    core = Loop(DATUM, LoopConfig())
    # GPS 40 m off (trusted after 5 s of good-looking fixes, the filter starts on it), then
    # gone; vision is right all along
    drive(core, 8, rng, gps_error=lambda t: (40.0, 0.0), vision_on=False)
    assert core.initialised and core.counts["initialised_by_gps"] == 1
    trace = drive(core, 20, rng, gps_error=lambda t: False, start=8.0)
    assert core.counts["vision_resets"] == 1
    assert trace[-1][1] < 2.0
    assert any(e.sensor == "filter" and "vision" in e.reason for e in core.events)


def test_a_gga_goes_in_as_it_arrives_and_its_epoch_only_adds_the_velocity():
    from firmware_bridge.nmea.encode import encode_epoch
    from firmware_bridge.nmea.reader import NmeaReader
    from firmware_bridge.nmea.sentences import GGA

    rng = np.random.default_rng(8)
    core = Loop(DATUM, LoopConfig())
    drive(core, 30, rng)
    assert core.gps_health.state == "ok"
    t = 30.0
    e, n = truth(t)
    jumped = gps_fix(t, e + 25.0, n + 10.0)                 # a multipath jump
    reader = NmeaReader()
    sentences = reader.feed(b"".join(encode_epoch(jumped, ("GGA", "RMC", "VTG", "GSA"), "GP")), t + 0.2)
    gga = next(s for s in sentences if isinstance(s, GGA))
    accepted = core.filter.counts["gps_accepted"]
    velocity = core.filter.counts["gps_velocity_accepted"]
    core.handle(GgaEvent(t + 0.2, gga))                    # 0.2 s after its time, not 0.8
    assert core.gps_health.state == "degraded" and core.events[-1].t == pytest.approx(t + 0.2)
    core.handle(GpsEpochEvent(t + 0.8, jumped))     # the epoch: its position not tested again, its velocity left out too
    assert core.filter.counts["gps_accepted"] == accepted
    assert core.filter.counts["gps_velocity_accepted"] == velocity


def test_the_loop_refuses_an_event_it_does_not_know():
    with pytest.raises(TypeError, match="no str"):
        Loop(DATUM, LoopConfig()).handle("gps")


def test_the_filter_prior_only_shortlists_and_associates():
    """The prior the loop offers vision is a typed estimate, never a measurement row."""
    rng = np.random.default_rng(9)
    core = Loop(DATUM, LoopConfig())
    drive(core, 20, rng)
    prior = core.prior(20.0)
    e, n = truth(20.0)
    assert prior is not None and math.hypot(prior.east_m - e, prior.north_m - n) < 3.0
    assert prior.sigma_m >= LoopConfig().vision.prior_sigma_floor_m
    nis = core.nis_report()
    assert nis["vision"]["n"] > 0 and nis["vision"]["dof"] == 3 and 0 < nis["vision"]["inside_gate"] <= 1


def _odometry(t0, t1, speed, sigma_m=0.004):
    from edge.odometry.ground_plane import PlanarMotion
    from edge.odometry.visual import OdometryStep
    motion = PlanarMotion(speed * (t1 - t0), 0.0, 0.0, np.diag([sigma_m ** 2, sigma_m ** 2, 1e-6]), 1e-3, 120, 4)
    return OdometryEvent(t1 + 0.01, OdometryStep(t0, t1, motion))


def test_visual_odometry_moves_the_dead_reckoning_through_an_outage():
    """GPS gone and no vision: the filter keeps the speed it had (1.2 m/s); the robot stops,
    and only the odometry says so. Without it the fix runs on at 1.2 m/s."""
    runs = {}
    for with_odometry in (False, True):
        rng = np.random.default_rng(8)
        core = Loop(DATUM, LoopConfig())
        core.handle(_odometry(0.0, 0.1, 1.2))
        assert core.counts["odometry_before_fix"] == 1          # motion alone places nothing
        drive(core, 30, rng, vision_on=False)
        at_stop = core.state(30.0)
        for k in range(1, 101):                                 # 10 s standing, GPS silent, no vision
            t = 30.0 + k / 10
            core.handle(compass(t, HEADING, 46.0))
            if with_odometry:
                core.handle(_odometry(t - 0.1, t, rng.normal(0.0, 0.05)))
        end = core.state(40.0)
        runs[with_odometry] = (math.hypot(end.east_m - at_stop.east_m, end.north_m - at_stop.north_m), end, core)
    moved_without, _, _ = runs[False]
    moved_with, end, core = runs[True]
    assert moved_without > 8.0                                  # dead reckoning at the old speed
    assert moved_with < 1.5 and end.speed_mps < 0.15             # the odometry stopped it
    assert core.counts["odometry_steps"] == 101
    # the stop is a step from 1.2 m/s to 0: the gate refuses the first few, until the speed's
    # process noise has widened it
    assert core.filter.counts["odometry_accepted"] >= 90
    assert core.nis["odometry"] and all(s.dof == 1 for s in core.nis["odometry"])


def test_a_measured_dead_reckoning_referees_a_hidden_gps_offset_for_longer():
    """A hidden 10 m GPS offset for 30 s, no vision: without odometry the loop re-anchors on the bad
    fixes after health.reanchor_s (its dead reckoning is no referee); with the motion measured all
    along it keeps disputing them (health.reanchor_measured_s) and stays on the track."""
    errors = {}
    for with_odometry in (False, True):
        rng = np.random.default_rng(9)
        core = Loop(DATUM, LoopConfig())
        trace = drive(core, 80, rng, gps_error=lambda t: (8.0, 6.0) if 40 <= t < 70 else None, vision_on=False,
                      odometry=with_odometry)
        errors[with_odometry] = (max(d for t, d, *_ in trace if 40 <= t < 70), core.counts["reanchored_on_gps"])
    worst_without, reanchored_without = errors[False]
    worst_with, reanchored_with = errors[True]
    assert reanchored_without >= 1 and worst_without > 7.0
    assert reanchored_with == 0 and worst_with < 4.0


def test_a_broken_odometry_run_spends_the_dead_reckoning_budget_only_for_its_gap():
    """The same hidden 10 m offset from 40 s, odometry measuring the motion but for one gap (a
    turn, frame pairs without a step). A 4 s gap 10 s into the dispute counts 4 s against
    health.reanchor_s and the measured rest a sixth of its length, so the loop keeps disputing the
    bad fixes. (Before, any gap of 3 s made a new run, and the loop re-anchored on them after
    reanchor_s: on phone-grade-urban-canyon-s101 at 2 frames/s onto a 60 m jump.) A gap from
    before the dispute until 12 s into it leaves the motion model alone to referee: the filter's
    sigma grows until the bad fixes pass its tests, and it follows them, as without odometry."""
    outcome = {}
    for gap in ((50.0, 54.0), (38.0, 52.0)):
        rng = np.random.default_rng(9)
        core = Loop(DATUM, LoopConfig())
        trace = drive(core, 80, rng, gps_error=lambda t: (8.0, 6.0) if 40 <= t < 70 else None, vision_on=False,
                      odometry=lambda t, gap=gap: not gap[0] <= t < gap[1])
        outcome[gap] = (core.counts["reanchored_on_gps"], max(d for t, d, *_ in trace if 40 <= t < 70))
    assert outcome[(50.0, 54.0)][0] == 0 and outcome[(50.0, 54.0)][1] < 4.0
    assert outcome[(38.0, 52.0)][1] > 7.0


def test_a_jump_that_vision_measured_is_not_re_anchored_on_while_vision_is_dark():
    """A hidden 25 m GPS jump from 40 to 80 s. Vision sees the first 5 s of it (it agrees with the
    filter and measures the receiver's offset), then is dark for 20 s, and odometry for the first
    11 s of that (a turn): past health.reanchor_s of unmeasured dead reckoning. The fixes keep the
    offset vision measured, so the dead reckoning went where they went: the loop does not re-anchor
    on them, and stays on the track.
    (ublox-m8-urban-canyon-s91 at 2 frames/s: re-anchored 14 s into a 25 m jump at 58a5bb0.) Where
    the jump changes while vision is dark, nothing measured the new offset: the loop re-anchors on
    it after health.reanchor_s, as on any dispute vision did not see."""
    outcome = {}
    for changes in (False, True):
        rng = np.random.default_rng(9)
        core = Loop(DATUM, LoopConfig())

        def jump(t, changes=changes):
            if not 40 <= t < 80:
                return None
            return (35.0, 30.0) if changes and t >= 50 else (20.0, 15.0)

        trace = drive(core, 100, rng, gps_error=jump, vision_on=lambda t: not 45 <= t < 65,
                      odometry=lambda t: not 45 <= t < 56)
        outcome[changes] = (core.counts["reanchored_on_gps"], core.counts["reanchor_withheld_jump"],
                            max(d for t, d, *_ in trace if 40 <= t < 65), core)
    reanchored, withheld, worst, core = outcome[False]
    assert reanchored == 0 and withheld > 0 and worst < 3.0
    said = [e for e in core.events if e.sensor == "filter" and e.new == "gps jump known"]
    assert len(said) == 1 and 55.0 <= said[0].t < 57.0            # once, when the budget ran out
    assert "from the filter as when vision last confirmed it" in said[0].reason
    reanchored, withheld, worst, _ = outcome[True]
    assert reanchored >= 1 and worst > 20.0


def test_a_look_alike_that_vision_moved_the_filter_onto_is_no_jump_of_the_receiver():
    """Good GPS but for one epoch of HDOP 6 at 39 s, when vision starts seeing a look-alike place
    36 m off: with GPS untrusted its refused fixes move the filter onto vision, and then the good
    receiver disputes a filter that vision placed, and vision disagrees with it. That is no jump
    vision saw the receiver make (the filter's place did not come from it): when vision goes dark
    at 50 s the loop re-anchors on the receiver after health.reanchor_s of dead reckoning and is
    back on the track, not held on the look-alike for health.reanchor_measured_s."""
    rng = np.random.default_rng(12)
    core = Loop(DATUM, LoopConfig())
    trace = drive(core, 100, rng, vision_on=lambda t: t < 50, vision_offset=lambda t: (30.0, 20.0) if t >= 38.5 else None,
                  gps_kw=lambda t: {"hdop": 6.0, "sats": 4} if 38.5 <= t < 40.5 else {})
    assert core.counts["vision_resets"] == 1                 # onto the look-alike
    assert max(d for t, d, *_ in trace if 42 <= t < 50) > 30.0
    assert core.counts["reanchored_on_gps"] == 1 and core.counts["reanchor_withheld_jump"] == 0
    reanchor = next(e for e in core.events if e.sensor == "filter" and e.new == "gps")
    assert reanchor.t < 50.0 + 2 * LoopConfig().health.reanchor_s
    assert max(d for t, d, *_ in trace if 70 <= t < 100) < 4.0


def test_after_a_re_anchor_on_disputed_gps_the_measured_motion_waits_no_longer():
    """A hidden 25 m offset from 30 to 60 s, odometry only from 45 s: the loop re-anchors onto the
    bad fixes after health.reanchor_s (no measured motion referees them). When the good fixes come
    back they dispute a filter whose anchor was itself a disputed fix: odometry measured the motion
    from there, but from a wrong place, so the loop re-anchors after health.reanchor_s again instead
    of riding 25 m off for health.reanchor_measured_s (urban-canyon-s81 at d45aaca)."""
    rng = np.random.default_rng(9)
    core = Loop(DATUM, LoopConfig())
    trace = drive(core, 130, rng, gps_error=lambda t: (20.0, 15.0) if 30 <= t < 60 else None, vision_on=False,
                  odometry=lambda t: t >= 45)
    assert core.counts["reanchored_on_gps"] == 2                 # onto the bad fixes, then back
    assert max(d for t, d, *_ in trace if 80 <= t < 130) < 4.0
    assert trace[-1][2] == "ok"



@pytest.mark.slow              # fifteen minutes of drive: ten seconds
def test_a_receiver_noisier_than_its_preset_is_learned_into_the_filters_gps_model():
    """2.5 m of extra white noise per axis on every fix (about 3.4 times the variance the shipped
    preset gives a fix at HDOP 0.95), no vision: with the preset's model as written the NIS tests
    fire every half a minute and the filter trusts the fixes too much; learned (the shipped
    health.nis_adapt_tau_s), the filter takes the receiver's variance times the scale, the alarms
    all but stop and the fused track is better, and the loop says the preset does not fit."""
    results = {}
    for tau in (0.0, 300.0):
        rng, noise = np.random.default_rng(0), np.random.default_rng(100)
        cfg = LoopConfig()
        cfg.health.nis_adapt_tau_s = tau
        core = Loop(DATUM, cfg)
        trace = drive(core, 900, rng, gps_error=lambda t: tuple(noise.normal(0, 2.5, 2)), vision_on=False)
        alarms = [e for e in core.events if e.sensor == "gps" and e.new == "degraded"]
        results[tau] = (len(alarms), float(np.mean([d for t, d, *_ in trace if t > 300])), core)
    assert results[0.0][0] >= 15 and results[0.0][2].filter.gps_scale == 1.0
    assert results[300.0][0] <= 2
    learned = results[300.0][2]
    assert 1.8 < learned.filter.gps_scale < 4.0                 # the NIS its learning ends on: consistent
    assert results[300.0][1] < 0.7 * results[0.0][1]
    said = [e for e in learned.events if e.sensor == "filter" and e.new == "gps scaled"]
    assert len(said) == 1 and said[0].t >= 300.0          # once, and only after a whole window learned
    assert learned.gps_scale_seen["seconds_scaled"] > 600


def test_a_matched_receiver_leaves_the_gps_model_as_configured():
    rng = np.random.default_rng(3)
    core = Loop(DATUM, LoopConfig())
    drive(core, 600, rng, vision_on=False)
    assert core.filter.gps_scale == 1.0 and core.gps_scale_seen["max"] == 1.0


@pytest.mark.parametrize("learn_from_vision", [False, True])
def test_the_compass_learns_against_the_maps_heading_where_gps_gives_no_course(learn_from_vision):
    """``compass.learn_from_vision``: with GPS out from the start, no course to learn against;
    verified vision fixes sure of their heading (0.5 deg here, as a map's PnP) teach the compass's
    offset (8 deg) and it is taken off the readings. Without the setting, nothing is learned."""
    from edge.loop.config import parse_config
    rng = np.random.default_rng(11)
    cfg = parse_config(f"[compass]\nlearn_from_vision = {'true' if learn_from_vision else 'false'}\n")
    core = Loop(DATUM, cfg)
    for k in range(1, 60 * 75 + 1):
        t = k / 75
        core.handle(compass(t, HEADING + 8.0 + rng.normal(0, 0.5), 46.0 + rng.normal(0, 0.2)))
        if k % 25 == 0:
            e, n = truth(t - 0.1)
            fix = Estimate("landmarks", 0.0, 0.0, 0.0, e + rng.normal(0, 0.5), n + rng.normal(0, 0.5),
                           HEADING + rng.normal(0, 0.5), 0.5, 0.5, "landmarks", support=PLACE_SUPPORT)
            core.handle(seen(t - 0.1, fix, 0.1))
        if k % 15 == 0:
            core.publish(t)
    learned = core.counts["compass_learned_from_vision"]
    if not learn_from_vision:
        assert learned == 0 and core.learning.samples == 0
        return
    assert learned >= core.learning.config.min_samples and core.learning.samples == learned
    assert core.learning.error_deg(HEADING, SPEED)[0] == pytest.approx(8.0, abs=1.0)
    assert core.counts["compass_corrected"] > 0


class _EventSink:
    """A sink that keeps the health events each output epoch sends."""

    def __init__(self):
        self.events = []

    def gps(self, reading):
        pass

    def vision(self, result):
        pass

    def fused(self, state, events, status):
        self.events += events


def _flapping(t):                          # revealed degradation for 3 s of every 12
    return {"hdop": 6.0, "sats": 4} if t % 12 < 3 else {}


def test_a_bounded_loop_keeps_the_newest_events_and_publishes_every_one():
    """``event_history`` (the service's bound): the loop keeps the newest events only, counts
    them all, and every event still reaches the sinks as it happens; the health monitors keep
    no transitions once the loop has said them. Unbounded (a replay), the same drive keeps all."""
    runs = {}
    for bound in (None, 4):
        sink = _EventSink()
        core = Loop(DATUM, LoopConfig(), sinks=(sink,), event_history=bound)
        drive(core, 120, np.random.default_rng(13), gps_kw=_flapping)
        runs[bound] = (core, sink)
    full, full_sink = runs[None]
    bounded, bounded_sink = runs[4]
    assert full.events_total == len(full.events) >= 15
    assert bounded.events_total == full.events_total
    assert list(bounded.events) == full.events[-4:]
    assert bounded_sink.events == full_sink.events == full.events      # nothing lost on the way out
    assert bounded.gps_health.transitions == [] and len(full.gps_health.transitions) >= 15


def test_more_events_between_two_epochs_than_the_bound_all_reach_the_sinks():
    """The bound keeps the loop's own log short, not what an epoch sends: a minute of flapping GPS
    said between two output epochs (the drive's epochs only read the state) reaches the sink
    whole at the next one, the log keeping the newest two."""
    from types import SimpleNamespace

    sink = _EventSink()
    core = Loop(DATUM, LoopConfig(), sinks=(sink,), event_history=2)
    drive(SimpleNamespace(handle=core.handle, publish=core.state), 60, np.random.default_rng(13), gps_kw=_flapping)
    assert core.events_total > 2 and sink.events == []
    core.publish(60.0)
    assert len(sink.events) == core.events_total
    assert list(core.events) == sink.events[-2:]
    core.publish(60.2)
    assert len(sink.events) == core.events_total              # each event sent once
