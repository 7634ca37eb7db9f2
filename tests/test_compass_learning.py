"""In-motion compass learning (edge/compass/learning.py): pure maths against synthetic drives."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from edge.compass.learning import CompassLearning, regressors, tilt_heading_sigma_deg


def _drive(learner, truth, headings, speeds, rng, course_sigma=3.0, t0=0.0):
    """Feed pairs whose compass error is ``truth(psi, s)`` and whose course has noise."""
    for k, (psi, s) in enumerate(zip(headings, speeds)):
        e = truth(psi, s)
        compass_true = psi + e
        course = psi + rng.normal(0.0, course_sigma)
        learner.learn(t0 + k, compass_true, course, s, 0.0)


@settings(max_examples=25, deadline=None)
@given(kx=st.floats(-8, 8), ky=st.floats(-8, 8), hx=st.floats(-4, 4), hy=st.floats(-4, 4), seed=st.integers(0, 1000))
@example(kx=0.0, ky=0.0, hx=0.0, hy=2.0, seed=385)      # found in CI-like runs: 1.59 deg left at 0.8 m/s, sigma 0.40
def test_a_motor_field_and_a_hard_iron_residue_are_learned_and_taken_off(kx, ky, hx, hy, seed):
    """Twenty minutes of headings all round at 0.8 to 1.5 m/s, a 3-degree course noise: the
    correction leaves at most 1.5 deg, and of a large error, a fifth, or where the fit itself is
    less certain (at the ends of the speed range the motor term and the hard iron are nearly the
    same regressor), what its own sigma allows: within four of them, and the shrinkage of a
    correction near its noise takes off up to one more."""
    rng = np.random.default_rng(seed)

    def truth(psi, s):
        r = math.radians(psi)
        return hx * math.sin(r) + hy * math.cos(r) + s * (kx * math.sin(r) + ky * math.cos(r))

    learner = CompassLearning()
    n = 1200
    _drive(learner, truth, rng.uniform(0, 360, n), rng.uniform(0.8, 1.5, n), rng)
    for psi in range(0, 360, 30):
        for s in (0.8, 1.2, 1.5):
            e = truth(psi, s)
            left = e - learner.correction_deg(psi + e, s)
            _, sigma = learner.error_deg(psi, s)
            assert abs(left) < max(1.5, 0.2 * abs(e), 5.0 * sigma), (psi, s, e, left, sigma)


def test_a_good_compass_is_left_as_it_is():
    rng = np.random.default_rng(1)
    learner = CompassLearning()
    _drive(learner, lambda psi, s: 0.0, rng.uniform(0, 360, 600), rng.uniform(0.8, 1.5, 600), rng)
    corrections = [abs(learner.correction_deg(psi, 1.2)) for psi in range(0, 360, 10)]
    assert max(corrections) < 0.3


def test_along_one_street_the_driven_headings_are_corrected_and_the_others_are_not():
    """Two headings and one speed: the terms cannot be told apart, their sum there can."""
    rng = np.random.default_rng(2)
    learner = CompassLearning()

    def truth(psi, s):
        return 5.0 * s * math.sin(math.radians(psi) + 0.7)

    headings = np.where(rng.random(400) < 0.5, 40.0, 220.0) + rng.normal(0, 2, 400)
    _drive(learner, truth, headings, np.full(400, 1.1) + rng.normal(0, 0.03, 400), rng)
    for psi in (40.0, 220.0):
        assert abs(truth(psi, 1.1) - learner.correction_deg(psi, 1.1)) < 1.0
    error, sigma = learner.error_deg(130.0, 1.1)          # never driven: uncertain, so not applied
    assert sigma > learner.config.apply_below_deg and learner.correction_deg(130.0, 1.1) == 0.0


def test_nothing_is_learned_slow_turning_or_from_a_wild_course():
    learner = CompassLearning()
    assert not learner.learn(0.0, 10.0, 10.0, 0.3, 0.0)        # too slow
    assert not learner.learn(1.0, 10.0, 10.0, 1.2, 20.0)       # turning
    assert not learner.learn(2.0, 10.0, 80.0, 1.2, 0.0)        # 70 deg: no compass error
    assert learner.samples == 0 and learner.skipped == 1
    assert learner.correction_deg(10.0, 1.2) == 0.0                   # nothing learned: nothing applied


def test_a_reference_that_needs_no_motion_is_learned_at_rest_and_tells_the_motor_term_apart():
    """``any_speed``: a map's heading is as good stopped as moving, so pairs at rest are learned;
    along one street (two headings) at rest and at one cruise speed, the once-per-turn term and the
    motor term, which one speed cannot tell apart, are both taken off at the driven headings and
    at rest (a course-only fit never sees a speed of zero)."""
    rng = np.random.default_rng(7)

    def truth(psi, s):
        return 3.0 * math.cos(math.radians(psi)) + 5.0 * s * math.sin(math.radians(psi))

    vision = CompassLearning()
    assert not vision.learn(0.0, 10.0, 10.0, 0.0, 0.0)                   # at rest, a course: no
    assert vision.learn(0.0, 10.0, 10.0, 0.0, 0.0, any_speed=True)       # at rest, a map's heading: yes
    assert not vision.learn(1.0, 10.0, 10.0, 0.0, 20.0, any_speed=True)  # still not while turning
    for k in range(800):
        psi = 80.0 if (k // 100) % 2 == 0 else 260.0
        s = 0.0 if k % 5 == 0 else 1.2
        vision.learn(2.0 + k, psi + truth(psi, s) + rng.normal(0, 1.0), psi + rng.normal(0, 0.5), s, 0.0,
                     any_speed=True)
    for psi in (80.0, 260.0):
        for s in (0.0, 1.2):
            e = truth(psi, s)
            assert abs(e - vision.correction_deg(psi + e, s)) < 1.0, (psi, s, e)


def test_an_old_error_is_forgotten():
    rng = np.random.default_rng(3)
    learner = CompassLearning()
    headings, speeds = rng.uniform(0, 360, 600), rng.uniform(0.8, 1.5, 600)
    _drive(learner, lambda psi, s: 6.0 * math.cos(math.radians(psi)), headings, speeds, rng)
    _drive(learner, lambda psi, s: 0.0, headings, speeds, rng, t0=3000.0)   # recalibrated
    assert abs(learner.correction_deg(0.0, 1.2)) < 1.5


@given(st.floats(0, 360), st.floats(0, 2))
def test_the_regressors_are_the_model(psi, s):
    x = regressors(psi, s)
    assert x[0] == 1.0 and x[3] == pytest.approx(s * x[1]) and x[4] == pytest.approx(s * x[2])
    assert x[1] ** 2 + x[2] ** 2 == pytest.approx(1.0)


def test_the_tilt_budget_is_tan_inclination_times_the_tilt():
    assert tilt_heading_sigma_deg(2.0, 49.0) == pytest.approx(2.0 * 1.1504, rel=1e-3)
    assert tilt_heading_sigma_deg(2.0, 0.0) == 0.0              # at the magnetic equator tilt costs nothing
    assert tilt_heading_sigma_deg(2.0, 70.0) > 2.5 * 2.0         # at high latitudes it costs most


def test_a_motor_field_is_reported_only_where_the_drive_shows_it():
    rng = np.random.default_rng(4)
    motor = CompassLearning()
    _drive(motor, lambda psi, s: 6.0 * s * math.sin(math.radians(psi)), rng.uniform(0, 360, 900),
           rng.uniform(0.3, 1.5, 900) + 0.5, rng)
    assert motor.motor_field_found(3.0) and motor.motor_deg_at_full_speed() == pytest.approx(9.0, abs=1.5)
    street = CompassLearning()      # one street, one speed: a once-per-turn error is no motor field
    headings = np.where(rng.random(400) < 0.5, 40.0, 220.0)
    _drive(street, lambda psi, s: 4.0 * math.sin(math.radians(psi)), headings, np.full(400, 1.1), rng)
    assert not street.motor_field_found(3.0)


@pytest.mark.parametrize("rate_hz", [1.0, 5.0])
def test_a_level_compass_on_one_street_at_one_speed_shows_no_motor_field(rate_hz):
    """The first minute on one heading at a cruise speed, a compass 2 deg off: the speed term
    cannot be told from the offset, so no motor field is reported (a prior once in units of
    the residual's spread reported 25 to 29 deg here), and the offset is still corrected."""
    rng = np.random.default_rng(5)
    learner = CompassLearning()
    n = int(60 * rate_hz) + 10
    for k in range(n):
        s = 0.92 + rng.normal(0, 0.02)
        learner.learn(k / rate_hz, 100.0 + 2.0 + rng.normal(0, 0.3), 100.0 + rng.normal(0, 3.0), s, 0.0)
    assert learner.ready
    assert not learner.motor_field_found(3.0)
    assert learner.motor_sigma_deg_at_full_speed() > 5.0
    assert abs(learner.correction_deg(102.0, 0.92) - 2.0) < 1.0
