"""The survey's headings (edge_tools.mapping.survey): a compass whose reading disagrees with the
GPS track's course by more than the course itself can be wrong (a miscalibrated compass: the
real GoPro clip reads 57 degrees off its 13 m walk) has that bias applied to the keyframes'
headings; a bias within the course's own error is only reported."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.geodesy import Datum
from edge.intrinsics import CameraIntrinsics
from edge_tools.mapping.survey import COMPASS_TRUST_DEG, Survey, course_sigma_deg, smooth


def walk(compass_offset_deg: float, seconds: float = 10.0, speed_mps: float = 1.3, course_deg: float = 149.0,
         sigma_m: float = 6.3, seed: int = 0) -> Survey:
    """A straight walk at ``course_deg`` with GPS at 18 Hz (centimetres of scatter, as the clip's)
    and a compass at 25 Hz reading ``compass_offset_deg`` off the course (true, noise 1 deg)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 1 / 18)
    h = math.radians(course_deg)
    en = np.column_stack([np.sin(h), np.cos(h)]) * (speed_mps * t)[:, None] + rng.normal(0, 0.05, (len(t), 2))
    ct = np.arange(0.0, seconds, 1 / 25)
    compass = (course_deg + compass_offset_deg + rng.normal(0, 1.0, len(ct))) % 360.0
    return Survey("walk", Datum(0.0, 0.0, 0.0), CameraIntrinsics(320, 240, 200, 200, 160, 120), 0.0, t, en,
                  np.full(len(t), sigma_m), ct, compass, duration_s=seconds)


def test_a_compass_far_off_the_track_is_corrected_by_its_bias():
    tr = smooth(walk(57.0))
    assert tr.compass_bias_deg == pytest.approx(-57.0, abs=2.0)
    assert tr.compass_bias_applied
    moving = tr.speed_mps > 0.5
    err = (tr.heading_deg[moving] - 149.0 + 180.0) % 360.0 - 180.0
    assert np.abs(np.median(err)) < 2.0


@pytest.mark.parametrize("offset", [5.0, -12.0])
def test_a_bias_a_calibrated_compass_could_have_is_reported_not_applied(offset):
    tr = smooth(walk(offset))
    assert tr.compass_bias_deg == pytest.approx(-offset, abs=2.0)
    assert not tr.compass_bias_applied
    moving = tr.speed_mps > 0.5
    err = (tr.heading_deg[moving] - (149.0 + offset) + 180.0) % 360.0 - 180.0
    assert np.abs(np.median(err)) < 2.0                 # the headings are the compass's


def test_a_walk_too_short_to_fix_its_course_keeps_the_compass():
    """20 degrees off, beyond COMPASS_TRUST_DEG, but 3.5 s of walk at 0.6 m/s fixes its course to
    no better than that: the compass stands."""
    tr = smooth(walk(20.0, seconds=3.5, speed_mps=0.6))
    assert abs(tr.compass_bias_deg) > COMPASS_TRUST_DEG
    assert tr.course_sigma_deg is not None and 3.0 * tr.course_sigma_deg > abs(tr.compass_bias_deg)
    assert not tr.compass_bias_applied


@settings(max_examples=50, deadline=None)
@given(st.floats(1.0, 600.0), st.floats(1.0, 5000.0), st.floats(0.1, 10.0), st.floats(1.0, 600.0))
def test_the_course_sigma_shrinks_with_length_and_grows_with_time(seconds, metres, sigma_m, tau_s):
    s = course_sigma_deg(seconds, metres, sigma_m, tau_s)
    assert 0.0 < s < 90.0
    assert course_sigma_deg(seconds, 2 * metres, sigma_m, tau_s) < s
    assert course_sigma_deg(2 * seconds, metres, sigma_m, tau_s) >= s
    assert course_sigma_deg(seconds, metres, 2 * sigma_m, tau_s) > s
    assert course_sigma_deg(seconds, 0.0, sigma_m, tau_s) == 90.0
