"""Only a sensor that measures the heading confirms the filter's heading: a GPS position does not.
A filter whose heading ran away (a turn it overshot) while the robot stands on good GPS is reset
to a trusted compass after COMPASS_REFUSALS_TO_RESET refusals, not held there by the positions."""

from __future__ import annotations

import datetime as dt

import numpy as np

from edge.adapters.compass import CompassSample
from edge.angles import angle_diff, magnetic_from_true_deg
from edge.geodesy import local_to_geodetic
from edge.loop.config import LoopConfig
from edge.loop.events import CompassEvent, GpsEpochEvent
from edge.loop.loop import COMPASS_REFUSALS_TO_RESET, Loop
from firmware_bridge.nmea.fix import GpsFix
from tests.test_loop_core import DATUM, T0

HEADING = 40.0


def standing_fix(t: float) -> GpsFix:
    lat, lon = local_to_geodetic(5.0, 7.0, DATUM)
    return GpsFix(utc=T0 + dt.timedelta(seconds=t), lat_deg=float(lat), lon_deg=float(lon), alt_msl_m=60.0,
                  quality=1, satellites=9, hdop=0.95, rmc_status="A", speed_mps=0.0, course_deg=None, t_mono=t + 0.2)


def feed(loop: Loop, t0: float, t1: float, rng) -> None:
    """Compass at 75 Hz (the true heading plus noise), a standing robot's GPS epoch each second."""
    decl = LoopConfig().compass.declination_deg
    for k in range(int(round((t1 - t0) * 75))):
        t = t0 + k / 75.0
        if abs(t - round(t)) < 0.5 / 75 and t > 0.5:
            loop.handle(GpsEpochEvent(t + 0.8, standing_fix(round(t))))
        magnetic = float(magnetic_from_true_deg(HEADING + rng.normal(0, 0.3), decl))
        loop.handle(CompassEvent(CompassSample(t, magnetic, 46.0 + rng.normal(0, 0.1))))


def test_a_runaway_heading_on_good_gps_is_reset_to_the_compass():
    rng = np.random.default_rng(4)
    loop = Loop(DATUM, LoopConfig())
    feed(loop, 0.0, 10.0, rng)
    assert loop.initialised and abs(angle_diff(loop.filter.state_at(10.0).heading_deg, HEADING)) < 2.0
    loop.filter.reset_heading(10.0, HEADING + 60.0, 1.0, "test: a turn the filter overshot")
    feed(loop, 10.0, 10.0 + (COMPASS_REFUSALS_TO_RESET + 2) / loop.config.compass.update_hz, rng)
    assert loop.counts["heading_resets"] == 1
    assert abs(angle_diff(loop.filter.state_at(loop.filter.t).heading_deg, HEADING)) < 2.0
    assert loop.counts["gps_epochs"] >= 10 and loop.gps_health.trusted     # the positions kept coming
