"""Safety off the map: the footprint (pure geometry, property-tested) and the loop's policy:
off the map vision sleeps and nothing of it is fused, a GPS fix off the map overrules a
placement by vision instead of being condemned by it, weak evidence is refused, and every
refusal is counted."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.geodesy import Datum, Plane, geodetic_to_local
from edge.loop.config import LoopConfig
from edge.loop.events import GpsEpochEvent
from edge.loop.loop import Loop
from edge.map.footprint import Footprint
from tests.test_loop_core import DATUM, HEADING, compass, drive, gps_fix, seen, truth, vision

coord = st.floats(-500, 500)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(coord, coord), min_size=1, max_size=30), coord, coord, st.floats(1.0, 40.0))
def test_the_footprint_is_the_union_of_discs(points, e, n, radius):
    fp = Footprint(np.array(points), radius)
    nearest = min(math.hypot(e - a, n - b) for a, b in points)
    assert fp.distance_m(e, n) == pytest.approx(nearest - radius, abs=1e-6)
    assert fp.contains(e, n) == (nearest <= radius + 1e-9) or abs(nearest - radius) < 1e-6
    for a, b in points:
        assert fp.contains(a, b)
    assert fp.distance_m(float("nan"), 0.0) == math.inf and not fp.contains(float("inf"), 0.0)


def test_a_footprint_round_trips_and_refuses_nonsense():
    fp = Footprint(np.array([[0.0, 0.0], [10.0, 0.0]]), 5.0)
    assert Footprint.from_json(fp.to_json()) .distance_m(20.0, 0.0) == pytest.approx(5.0)
    assert 150 < fp.area_m2(0.25) < 200          # two discs of r 5 m, 10 m apart: 78.5 * 2 - overlap
    for bad in (np.zeros((0, 2)), np.array([[np.nan, 0.0]])):
        with pytest.raises(ValueError):
            Footprint(bad, 5.0)
    with pytest.raises(ValueError):
        Footprint(np.zeros((1, 2)), 0.0)


def _street():
    """The map of the synthetic drive: keyframes every 2 m along it."""
    t = np.linspace(0, 120, 200)
    return Footprint(np.array([truth(x) for x in t]), 15.0)


FAR_DATUM = Datum(48.1173, 11.5167, 545.0)   # 9,000 km from the street, as a real clip was from the simulated one


def _far_loop():
    return Loop(Plane(DATUM), LoopConfig(), footprint=_street())


def test_gps_off_the_map_puts_vision_to_sleep_and_is_never_condemned():
    """The drive happens 9,000 km from the map; vision (which only knows the map) keeps matching
    the map. The first vision result comes before the first GPS fix: GPS overrules it."""
    rng = np.random.default_rng(1)
    loop = _far_loop()
    trace = drive(loop, 60, rng, gps_datum=FAR_DATUM)
    assert loop.plane.moved and loop.counts["plane_moved"] == 1
    assert loop.counts["vision_refused_off_map"] > 150 and loop.counts.get("initialised_by_vision", 0) <= 1
    assert loop.counts["vision_placement_overruled"] == loop.counts.get("initialised_by_vision", 0)
    # no vision fix reached the filter once the first GPS fix (0.8 s) said where the robot is
    assert all(r.t < 0.8 for r in loop.nis.get("vision", []))
    assert not loop.vision_wanted(60.0) and loop.where(60.0) == "off"
    assert trace[-1][2] == "ok" and all(m in ("gps", "none", "vision", "dead-reckoning") for *_, m in trace)
    assert not [e for e in loop.events if e.sensor == "gps" and e.new in ("suspect", "degraded")]
    # the fused track follows the GPS (in the loop's own plane, about the far datum)
    s = loop.state(60.0)
    e, n = geodetic_to_local(*loop.plane.to_geodetic(s.east_m, s.north_m), FAR_DATUM)
    assert math.hypot(e - truth(60.0)[0], n - truth(60.0)[1]) < 8.0


def test_a_gps_fix_off_the_map_overrules_a_placement_by_vision():
    rng = np.random.default_rng(2)
    loop = _far_loop()
    for k in range(1, 76):                                    # a second of compass and vision, no GPS yet
        loop.handle(compass(k / 75, 60.0, 46.0))
        if k % 25 == 0:
            loop.handle(seen(k / 75 - 0.1, vision(k / 75 - 0.1, rng)))
    assert loop.counts["initialised_by_vision"] == 1
    for s in range(2, 12):
        loop.handle(GpsEpochEvent(s + 0.8, gps_fix(s, *truth(s), datum=FAR_DATUM)))
        loop.publish(s + 0.9)
    assert loop.counts["vision_placement_overruled"] == 1
    st = loop.state(12.0)
    e, n = geodetic_to_local(*loop.plane.to_geodetic(st.east_m, st.north_m), FAR_DATUM)
    assert math.hypot(e - truth(12.0)[0], n - truth(12.0)[1]) < 10.0
    assert loop.gps_health.state == "ok" and not loop.vision_wanted(12.0)


def test_weak_evidence_and_fixes_past_the_footprint_are_refused_and_counted():
    rng = np.random.default_rng(3)
    loop = Loop(DATUM, LoopConfig(), footprint=_street())
    drive(loop, 20, rng)
    before = len(loop.nis["vision"])
    weak = vision(20.0, rng)
    weak.support = 3                                      # a look-alike: a few chance inliers
    loop.handle(seen(20.0, weak))
    assert loop.counts["vision_refused_weak_evidence"] == 1
    beyond = vision(20.1, rng)
    beyond.east_m += 60.0                                 # the solve extrapolated off the survey
    loop.handle(seen(20.1, beyond))
    assert loop.counts["vision_refused_fix_off_map"] == 1
    assert len(loop.nis["vision"]) == before


def test_vision_alone_needs_strong_evidence_to_place_the_filter():
    rng = np.random.default_rng(4)
    loop = Loop(DATUM, LoopConfig(), footprint=_street())
    fix = vision(1.0, rng)
    fix.support = LoopConfig().vision.init_min_support - 1
    loop.handle(seen(1.0, fix))
    assert not loop.initialised and loop.counts["vision_refused_weak_evidence"] == 1
    fix = vision(1.5, rng)
    loop.handle(seen(1.5, fix))
    assert loop.initialised and loop.counts["initialised_by_vision"] == 1


def test_after_a_re_anchor_on_gps_the_filter_is_no_longer_vision_placed():
    """Vision places the filter (no GPS for 20 s); then vision stops and GPS comes back 30 m along
    the street (on the map), disputed by the filter: the loop re-anchors on it. From then on the
    filter's place is the GPS's, so the next fix, 45 m across the street (off the map), is judged
    as GPS against GPS, not as overruling a placement by vision."""
    rng = np.random.default_rng(5)
    loop = Loop(DATUM, LoopConfig(), footprint=_street())
    drive(loop, 20, rng, gps_error=lambda t: False)
    assert loop.counts["initialised_by_vision"] == 1
    h = math.radians(60.0)
    along, across = (30 * math.sin(h), 30 * math.cos(h)), (45 * math.cos(h), -45 * math.sin(h))
    drive(loop, 40, rng, start=20, vision_on=False,
          gps_error=lambda t: across if loop.counts["reanchored_on_gps"] else along)
    assert loop.counts["reanchored_on_gps"] >= 1
    assert loop.counts.get("vision_placement_overruled", 0) == 0
    assert loop.where(60.0) == "off"                  # the GPS places it off the map: vision sleeps


def test_vision_that_beat_a_jumped_receiver_is_not_overruled_by_it_off_the_map():
    """A hidden multipath: GPS 30 m along the street with nothing else placing the filter, so the
    loop re-anchors on it; vision comes back and its consistent fixes move the filter onto
    vision, against the GPS then arriving. That receiver's next fixes, 45 m across the street (off
    the map), are judged by their innovations as any other: they do not overrule vision's
    placement, as a GPS fix off the map does where vision placed the filter without GPS. (On
    ublox-m8-urban-canyon-s91 at 2 frames/s such an overrule put the filter back onto a 24 m jump
    for 8 s.)"""
    rng = np.random.default_rng(6)
    loop = Loop(DATUM, LoopConfig(), footprint=_street())
    drive(loop, 20, rng)
    h = math.radians(HEADING)
    along, across = (30 * math.sin(h), 30 * math.cos(h)), (45 * math.cos(h), -45 * math.sin(h))
    drive(loop, 14, rng, start=20, vision_on=False, gps_error=lambda t: along)
    assert loop.counts["reanchored_on_gps"] == 1 and not loop.gps_health.trusted
    resets = []

    def error(t):
        if loop.counts["vision_resets"] and not resets:
            resets.append(t)
        return across if resets else along
    trace = drive(loop, 10, rng, start=34, gps_error=error)
    assert loop.counts["vision_resets"] >= 1 and resets
    assert loop.counts.get("vision_placement_overruled", 0) == 0
    after = [d for t, d, *_ in trace if resets[0] <= t <= resets[0] + 5]
    assert after and max(after) < 5.0, max(after)        # on vision's place, not 45 m across on the jump


def test_a_fix_the_filter_disputes_does_not_put_vision_to_sleep():
    """A hidden multipath jump 45 m across the street, off the map: the filter, placed by GPS it
    trusted, disputes those fixes on their innovations alone, so they do not say where the robot
    is: vision stays awake, its fixes are fused, and the filter stays on the street. (Before,
    such a jump put vision to sleep for as long as it lasted, and with nothing else placing the
    filter the loop re-anchored onto the jump.) Vision measured the jump, so when it goes dark the
    loop does not re-anchor on the jump for health.reanchor_measured_s."""
    rng = np.random.default_rng(7)
    loop = Loop(DATUM, LoopConfig(), footprint=_street())
    drive(loop, 20, rng)
    h = math.radians(HEADING)
    across = (45 * math.cos(h), -45 * math.sin(h))
    fused = len(loop.nis["vision"])
    trace = drive(loop, 30, rng, start=20, gps_error=lambda t: across)
    assert loop.gps_health.state == "degraded" and loop._gps_disputed
    assert loop.where(50.0) == "on" and loop.vision_wanted(50.0)
    assert loop.counts.get("vision_refused_off_map", 0) == 0 and len(loop.nis["vision"]) > fused + 60
    assert loop.counts.get("reanchored_on_gps", 0) == 0
    assert max(d for t, d, *_ in trace if t >= 22) < 5.0
    # vision goes dark: the fixes keep the offset vision measured, so the filter's dead reckoning
    # went where they went; the loop does not re-anchor on them after health.reanchor_s
    trace = drive(loop, 15, rng, start=50, vision_on=False, gps_error=lambda t: across)
    assert loop.counts.get("reanchored_on_gps", 0) == 0 and loop.counts["reanchor_withheld_jump"] > 0
    assert loop.where(65.0) == "on" and max(d for t, d, *_ in trace) < 5.0
    # ... until that measurement is health.reanchor_measured_s old: then the dispute has no referee
    # but the dead reckoning, the loop re-anchors on the receiver, and its fixes place the robot
    drive(loop, 50, rng, start=65, vision_on=False, gps_error=lambda t: across)
    reanchor = [e for e in loop.events if e.sensor == "filter" and e.new == "gps"]
    assert loop.counts["reanchored_on_gps"] == 1 and loop.where(115.0) == "off"
    assert 50.0 + LoopConfig().health.reanchor_measured_s <= reanchor[0].t < 115.0


@pytest.mark.parametrize("offset_m, refined", [(0.0, True), (60.0, False)])
def test_the_first_gps_fix_is_refined_by_a_vision_fix_too_weak_to_place_the_filter_alone(offset_m, refined):
    """Before the first GPS fix, vision fixes with fewer inliers than vision.init_min_support are
    refused (a look-alike place could give as many). The first GPS fix, 12 m off, places the
    filter; the newest such fix, within a second of it and inside the filter's gate, then says
    where in that place the robot is, as it would a moment later once placed: the first published
    fix is vision's, not the receiver's 12 m. A weak fix 60 m along the street (a look-alike) is
    outside the gate: the filter stays on the GPS fix."""
    rng = np.random.default_rng(8)
    loop = Loop(DATUM, LoopConfig(), footprint=_street())
    h = math.radians(HEADING)
    k = 0
    while not loop.initialised and k < 20 * 75:              # compass, weak vision at 3 Hz, GPS at 1 Hz
        k += 1
        t = k / 75
        loop.handle(compass(t, HEADING + rng.normal(0, 0.5), 46.0 + rng.normal(0, 0.2)))
        if k % 25 == 0:
            fix = vision(t - 0.1, rng, sigma=0.3, offset=(offset_m * math.sin(h), offset_m * math.cos(h)))
            fix.support = LoopConfig().vision.init_min_support - 10
            loop.handle(seen(t - 0.1, fix, 0.1))
        if k % 75 == 60:                                      # the receiver's bias: 12 m
            e, n = truth(t - 0.8)
            loop.handle(GpsEpochEvent(t, gps_fix(t - 0.8, e + 9.0, n - 8.0)))
    assert loop.counts["initialised_by_gps"] == 1 and loop.counts["vision_refused_weak_evidence"] >= 12
    assert loop.counts.get("first_fix_refined_by_vision", 0) == int(refined)
    st = loop.state(t)
    error = math.hypot(st.east_m - truth(t)[0], st.north_m - truth(t)[1])
    assert error < 1.5 if refined else error > 10.0, error
