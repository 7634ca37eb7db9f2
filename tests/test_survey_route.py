"""The simulator's survey drive: both sidewalks of the area, each both ways, no stops; and the
RTK-grade receiver's centimetre errors."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest

from sim.gps_model import GpsSimulator
from sim.motion import survey_duration_s, survey_path
from sim.world import build_world


@pytest.mark.parametrize("index", [0, 1])
def test_the_survey_walks_both_sidewalks_both_ways(index):
    world = build_world(0)
    area = world.areas[index]
    seed = 7 + index
    seconds = survey_duration_s(area, world.crossings.get(area.name, []), seed)
    tr = survey_path(area, world.crossings.get(area.name, []), seconds, np.random.default_rng(seed + 1))
    u, v = area.to_local(tr.east, tr.north)
    moving = tr.speed_mps > 0.1
    along = np.sign(np.cos(np.radians(tr.heading_deg - area.bearing_deg)))
    for side in (1, -1):
        on = moving & (np.sign(v) == side) & (np.abs(v) > 3.5)
        for direction in (1, -1):
            part = u[on & (along == direction)]
            assert part.max() - part.min() > 0.8 * (area.length_m - 8.0), (side, direction)
    walking = tr.t[moving]
    assert np.all(np.diff(walking) < 1.0)            # no stops on the way
    assert tr.speed_mps[-1] < 0.05 and walking[-1] < seconds - 4.0     # done, waiting at the end


def test_a_survey_too_short_for_its_route_is_refused(tmp_path):
    from sim.session import generate_session

    with pytest.raises(ValueError, match="give --duration"):
        generate_session(tmp_path / "s.mcap", "survey", 60.0, seed=4, camera=False, progress=None)


def test_an_rtk_receiver_errs_by_centimetres():
    from edge.geodesy import Datum, geodetic_to_local

    datum = Datum(35.71, 139.523, 60.0)
    gps = GpsSimulator(datum, dt.datetime(2026, 12, 13, tzinfo=dt.timezone.utc), np.random.default_rng(1), grade="rtk")
    errs = []
    for t in range(1, 120):
        fix, _ = gps.fix_at(float(t), np.array([10.0, 5.0, 0.0]), 90.0, 1.0)
        e, n = geodetic_to_local(fix.lat_deg, fix.lon_deg, datum)
        errs.append(np.hypot(e - 10.0, n - 5.0))
        assert fix.quality == 4
    assert np.mean(errs) < 0.05
    with pytest.raises(ValueError):
        GpsSimulator(datum, dt.datetime(2026, 12, 13, tzinfo=dt.timezone.utc), np.random.default_rng(1), grade="x")
