"""The motor field found at stops (edge/compass/motor.py): synthetic drives with tilt noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edge.compass.motor import MotorFieldProbe


def _drive(probe, k_deg_per_mps, rng, stops=4, turn_in_place_deg=0.0, tilt_sigma=2.9, tau=2.0, hz=10.0,
           u_turns=False):
    """Cruise 1.0 m/s, brake in 1.5 s, stand 8 s (turning in place by ``turn_in_place_deg``),
    start in 1.5 s; ``stops`` times (``u_turns``: the way back after each, as along one street).
    The compass reads heading + a motor term + a Gauss-Markov tilt error; the motor term is
    k x speed at heading 100 deg and turns with the heading as a field in the robot's frame does."""
    phases = [(20.0, lambda u: 1.0)]
    for _ in range(stops):
        phases += [(1.5, lambda u: 1.0 - u), (8.0, lambda u: 0.0), (1.5, lambda u: u), (20.0, lambda u: 1.0)]
    t, heading, tilt, done = 0.0, 100.0, 0.0, 0
    phi = math.exp(-1.0 / hz / tau)
    for j, (seconds, speed_of) in enumerate(phases):
        n = int(seconds * hz)
        for i in range(n):
            u = i / n
            speed = speed_of(u)
            if speed == 0.0:
                heading += turn_in_place_deg / n
            if u_turns and j % 4 == 0 and j and i == n // 2:
                heading += 180.0                  # mid-way along the cruise, far from either stop
            tilt = phi * tilt + math.sqrt(1 - phi * phi) * tilt_sigma * rng.normal()
            motor = k_deg_per_mps * speed * math.cos(math.radians(heading - 100.0))
            done += probe.feed(t, (heading + motor + tilt) % 360.0, speed)
            t += 1.0 / hz
    return done


def test_a_motor_field_shows_at_the_stops():
    """Found on 35 of 40 seeds of this drive, and on none of 120 without a field (tilt 2.5 deg,
    2 s: the compass-deck profile's); seed 4 is one of the 35."""
    rng = np.random.default_rng(4)
    probe = MotorFieldProbe()
    assert _drive(probe, 5.0, rng, stops=6) == 6
    assert probe.found(3.0)
    assert probe.motor_deg_at_full_speed() == pytest.approx(7.5, abs=2.5)


def test_along_one_street_the_motor_term_flips_with_the_heading_and_is_still_found():
    """Stops on both legs: the term is +k at 100 deg and -k at 280 deg. A mean over the stops
    would cancel it; the fit over the heading does not."""
    probe = MotorFieldProbe()
    _drive(probe, 5.0, np.random.default_rng(2), stops=8, u_turns=True)
    assert len(probe.k) >= 6 and abs(np.mean(probe.k)) < 2.0
    assert probe.found(3.0) and probe.motor_deg_at_full_speed() == pytest.approx(7.5, abs=2.5)


@pytest.mark.parametrize("seed", range(5))
def test_a_level_compass_without_motors_shows_none(seed):
    probe = MotorFieldProbe()
    _drive(probe, 0.0, np.random.default_rng(seed), stops=6)
    assert len(probe.k) >= 4 and not probe.found(3.0)


def test_a_turn_in_place_is_no_motor_field():
    probe = MotorFieldProbe()
    _drive(probe, 0.0, np.random.default_rng(7), turn_in_place_deg=30.0)
    assert probe.k == [] and probe.left_out["turned"] == 4 and not probe.found(3.0)


def test_a_stop_with_the_wrong_speed_pattern_is_not_measured():
    """Stopping and never driving on again, or a moment's pause: no stop is measured."""
    parked = MotorFieldProbe()
    for k in range(300):                    # 10 s at 1 m/s, then stands for 20 s
        t = k / 10.0
        parked.feed(t, 100.0, 1.0 if t < 10 else 0.0)
    assert parked.k == []
    paused = MotorFieldProbe()
    for k in range(400):                    # drives, pauses 1 s, drives
        t = k / 10.0
        paused.feed(t, 100.0, 0.0 if 20.0 <= t < 21.0 else 1.0)
    assert paused.k == [] and paused.left_out["short"] == 1


def test_too_few_stops_say_nothing():
    probe = MotorFieldProbe()
    _drive(probe, 8.0, np.random.default_rng(3), stops=3)
    assert len(probe.k) == 3 and not probe.found(3.0)
    assert probe.summary()["stops"] == 3
