"""Issue 16: the simulator's receiver and compass profiles, and the loop's receiver presets.

The profiles are real TOML files read by the simulator; a session simulated with one is read
back through the project's NMEA reader and the HMC5883L emulator and driver, as the loop reads it."""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
import subprocess
import sys

import numpy as np
import pytest

from edge.geodesy import Datum
from edge.loop.config import ConfigError, LoopConfig, default_config, parse_config, receiver_names
from sim.compass_model import CompassSimulator, platform_series, tilt_heading_error_per_deg, tilt_matrix
from sim.gps_model import GpsSimulator, schedule
from sim.profiles import (CompassProfile, GpsProfile, ProfileError, load_compass_profile, load_gps_profile,
                          shipped_profiles)

T0 = dt.datetime(2026, 12, 13, tzinfo=dt.timezone.utc)
DATUM = Datum(35.7, 139.5, 60.0)


def run_edge(*args):
    return subprocess.run([sys.executable, "-m", "edge_cli.main", *map(str, args)], capture_output=True, text=True,
                          timeout=120)


def test_the_shipped_profiles_load_and_the_paper_receiver_is_the_default():
    shipped = shipped_profiles()
    assert {"bu353s4", "ublox-m8", "phone-grade"} <= {n for n, s in shipped.items() if s == "gps"}
    assert {"compass-mast", "compass-deck"} <= {n for n, s in shipped.items() if s == "compass"}
    assert dataclasses.replace(load_gps_profile("bu353s4"), name="default") == GpsProfile()
    m8 = load_gps_profile("ublox-m8")
    assert m8.rate_hz == 5.0 and m8.sends_gst and m8.baud == 38400
    deck = load_compass_profile("compass-deck")
    assert deck.motor_field_uT > load_compass_profile("compass-mast").motor_field_uT > 0


@pytest.mark.parametrize("text, message", [
    ("[gps]\nbias_sigma = 2.0\n", "unknown key bias_sigma (did you mean bias_sigma_m?)"),
    ("[gps]\nrate_hz = 50.0\n", "rate_hz = 50.0 is outside 0.1..20"),
    ("[gps]\nmultipath_jump_m = [30.0, 10.0]\n", "min above max"),
    ("[gps]\nmultipath_jump_m = 10.0\n", "expected a [min, max] pair"),
    ("[gps]\nsends_gst = 1\n", "expected true or false"),
    ("[gps]\nmultipath_per_min = 20.0\n", "leaves no time between them"),
    ("[gps]\n[compass]\n", "unexpected [compass]"),
    ("[gps\n", "not TOML"),
])
def test_a_bad_profile_is_one_clear_error(tmp_path, text, message):
    path = tmp_path / "receiver.toml"
    path.write_text(text)
    with pytest.raises(ProfileError) as exc:
        load_gps_profile(path)
    assert message in str(exc.value) and str(path) in str(exc.value)


def test_a_compass_rate_must_be_the_chips(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[compass]\nrate_hz = 20.0\n")
    with pytest.raises(ProfileError, match="the HMC5883L runs at"):
        load_compass_profile(path)
    with pytest.raises(ProfileError, match="no such profile file"):
        load_compass_profile("no-such-mounting")


def _errors(profile: GpsProfile, seconds: float, seed: int = 0) -> np.ndarray:
    sim = GpsSimulator(DATUM, T0, np.random.default_rng(seed), [], profile=profile)
    return np.array([np.hypot(*sim.error_at(t)[0][:2]) for t in np.arange(0.0, seconds, 1.0 / profile.rate_hz)])


def test_each_receiver_has_the_error_its_profile_states():
    for name in ("bu353s4", "ublox-m8", "phone-grade"):
        p = load_gps_profile(name)
        per_axis = math.hypot(p.bias_sigma_m, p.white_sigma_m)
        mean = np.mean([_errors(p, 3600, seed).mean() for seed in range(3)])
        # a Rayleigh mean: sigma sqrt(pi/2); three hours of a slowly wandering bias: within a fifth
        assert mean == pytest.approx(per_axis * math.sqrt(math.pi / 2), rel=0.2), name


def test_a_receiver_that_sends_gst_states_its_error_and_hides_a_hidden_jump():
    p = load_gps_profile("ublox-m8")
    spans = schedule("urban-canyon", 900.0, np.random.default_rng(3), profile=p)
    assert spans and all(5.0 <= math.hypot(*d.offset_en) <= 30.0 for d in spans)
    sim = GpsSimulator(DATUM, T0, np.random.default_rng(4), spans, profile=p)
    stated = {True: [], False: [], None: []}
    for t in np.arange(1.0, 900.0, 0.2):
        fix, _ = sim.fix_at(float(t), np.zeros(3), 90.0, 1.0)
        active = [d for d in spans if d.active(t) and t - d.start_s > 2]
        key = None if not active else active[0].revealed
        stated[key].append(fix.sigma_lat_m)
    open_sky = np.median(stated[None])
    assert open_sky == pytest.approx(math.hypot(p.bias_sigma_m, p.white_sigma_m), rel=0.2)
    assert np.median(stated[True]) > 2 * open_sky             # a revealed jump raises the stated sigma
    assert np.median(stated[False]) == pytest.approx(open_sky, rel=0.15)   # a hidden one does not


def test_the_rates_of_degradation_follow_the_profile():
    busy = dataclasses.replace(GpsProfile(), multipath_per_min=2.0, multipath_hold_s=(5.0, 15.0))
    spans = schedule("urban-canyon", 3600.0, np.random.default_rng(0), profile=busy)
    assert len(spans) / 60.0 == pytest.approx(2.0, rel=0.15)
    hidden = dataclasses.replace(GpsProfile(), multipath_revealed_fraction=0.0)
    assert not any(d.revealed for d in schedule("urban-canyon", 3600.0, np.random.default_rng(0), profile=hidden))
    none = dataclasses.replace(GpsProfile(), outage_per_min=0.0)
    assert schedule("outage", 600.0, np.random.default_rng(0), profile=none) == []


def test_a_tilted_level_compass_errs_by_tan_inclination_times_the_tilt():
    sim = CompassSimulator(np.random.default_rng(0))
    worst = 0.0
    for heading in range(0, 360, 15):
        level = sim.field_chip(heading, 0.0, 0.0, noise=False)
        for roll, pitch in ((3.0, 0.0), (0.0, 3.0)):
            tilted = sim.field_chip(heading, 0.0, 0.0, noise=False, roll_deg=roll, pitch_deg=pitch)
            d = math.degrees(math.atan2(tilted[1], tilted[0]) - math.atan2(level[1], level[0]))
            worst = max(worst, abs((d + 180) % 360 - 180))
    assert worst == pytest.approx(3.0 * tilt_heading_error_per_deg(), rel=0.1)
    assert np.allclose(tilt_matrix(0.0, 0.0), np.eye(3))
    r = tilt_matrix(4.0, -2.0)
    assert np.allclose(r @ r.T, np.eye(3))


def test_a_default_compass_profile_draws_nothing_and_a_motor_field_follows_the_speed():
    t = np.arange(0.0, 60.0, 1 / 75)
    speed = np.clip(t / 10.0, 0.0, 1.5)
    rng = np.random.default_rng(0)
    level = platform_series(CompassProfile(), t, speed, rng)
    assert not level["roll_deg"].any() and level["motor_ga"] is None and level["drift_ga"] is None
    assert rng.random() == np.random.default_rng(0).random()        # the generator was not touched
    deck = platform_series(load_compass_profile("compass-deck"), t, speed, np.random.default_rng(1))
    field_ut = np.linalg.norm(deck["motor_ga"], axis=1) * 100
    assert field_ut[0] == 0.0 and field_ut[-1] == pytest.approx(6.0)
    assert np.std(deck["roll_deg"]) == pytest.approx(2.5, rel=0.4)


def test_receiver_presets_set_the_gps_model_and_a_users_key_wins():
    assert set(receiver_names()) >= {"bu353s4", "ublox-m8", "phone-grade"}
    assert default_config().to_json() == LoopConfig().to_json()        # the shipped preset is the defaults
    m8 = default_config("ublox-m8")
    assert (m8.gps.early_gga, m8.filter.gps_bias_tau_s, m8.health.nis_probability) == (False, 120.0, 0.99998)
    cfg = parse_config('[gps]\nreceiver = "phone-grade"\nuere_m = 9.0\n')
    assert (cfg.gps.receiver, cfg.gps.uere_m, cfg.filter.gps_bias_sigma_m) == ("phone-grade", 9.0, 6.0)
    assert parse_config('[gps]\nreceiver = "phone-grade"\n', receiver="ublox-m8").gps.receiver == "ublox-m8"
    with pytest.raises(ConfigError, match="did you mean ublox-m8"):
        parse_config('[gps]\nreceiver = "ublox"\n')


def test_the_tilt_budget_widens_the_compass_sigma():
    cfg = parse_config("[compass]\ntilt_sigma_deg = 2.5\n")
    assert cfg.compass.heading_sigma_deg == pytest.approx(math.hypot(2.0, 2.5 * math.tan(math.radians(49.0))))
    assert LoopConfig().compass.heading_sigma_deg == 2.0


@pytest.mark.slow
def test_a_session_with_profiles_is_read_back_as_the_loop_reads_it(tmp_path):
    out = tmp_path / "m8.mcap"
    r = run_edge("simulate", "session", "--scenario", "clear", "--duration", "20", "--seed", "5", "--gps-profile",
                 "ublox-m8", "--compass-profile", "compass-deck", "--no-camera", "--out", str(out))
    assert r.returncode == 0, r.stderr
    from edge.loop.playback import compass_events, gps_events, session_start_ns
    from edge.loop.events import GpsEpochEvent
    from edge.session.reader import SessionReader

    reader = SessionReader(out, quiet=True)
    t0 = session_start_ns(reader)
    epochs = [e.fix for e in gps_events(reader, t0) if isinstance(e, GpsEpochEvent)]
    assert len(epochs) == pytest.approx(19 * 5, abs=2)                 # 5 Hz
    assert all(f.sigma_lat_m is not None for f in epochs)              # GST parsed
    readings = list(compass_events(reader, t0))
    assert len(readings) == pytest.approx(20 * 15, abs=5)              # the deck chip at 15 Hz
    assert reader.metadata["gps"]["profile"]["name"] == "ublox-m8"
    bad = run_edge("simulate", "session", "--gps-profile", "nowhere", "--no-camera", "--out", str(tmp_path / "x.mcap"))
    assert bad.returncode != 0 and "no such profile file" in bad.stderr and "Traceback" not in bad.stderr
    both = run_edge("simulate", "session", "--gps-profile", "ublox-m8", "--gps-grade", "rtk", "--no-camera",
                    "--out", str(tmp_path / "y.mcap"))
    assert both.returncode != 0 and "give one" in both.stderr


@pytest.mark.slow
def test_a_replay_takes_the_receiver_preset_and_reports_what_the_compass_learned(tmp_path):
    out = tmp_path / "deck.mcap"
    r = run_edge("simulate", "session", "--scenario", "clear", "--duration", "90", "--seed", "6",
                 "--compass-profile", "compass-deck", "--no-camera", "--out", str(out))
    assert r.returncode == 0, r.stderr
    rep = run_edge("replay", str(out), "--receiver", "ublox-m8", "--no-camera", "--json", "--quiet")
    assert rep.returncode == 0, rep.stderr
    import json

    report = json.loads(rep.stdout)
    assert report["receiver"] == "ublox-m8" and report["frames"]["camera"] == 0
    learning = report["compass_learning"]
    assert learning["samples"] > 5 and learning["residual_sigma_deg"] is not None
    bad = run_edge("replay", str(out), "--receiver", "sirf", "--no-camera", "--quiet")
    assert bad.returncode != 0 and "no such receiver preset" in bad.stderr and "Traceback" not in bad.stderr
