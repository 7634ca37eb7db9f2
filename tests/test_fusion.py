"""The motion model (pure maths, property tests) and the fusion filter's behaviour: it
converges on noisy GPS, gates a jump, wraps headings, applies late measurements exactly by
revert and replay, drops and counts those past its horizon, and resets as operations."""

import math

import numpy as np
import pytest

from conftest import import_or_fail
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.fusion.chi2 import chi2_cdf, chi2_quantile
from edge.fusion.ekf import FilterConfig, FusionFilter, transition, transition_jacobian_and_noise
from edge.fusion.measurements import Measurement, Model
from edge.fusion.motion import ctrv, ctrv_jacobian, ctrv_jacobian_numeric, process_noise, wrap_pi

headings = st.floats(-math.pi, math.pi, allow_nan=False)
speeds = st.floats(0.0, 5.0)
dts = st.floats(0.01, 2.0)


@given(headings, speeds, dts)
def test_straight_motion_goes_along_the_heading(psi, v, dt):
    x = ctrv(np.array([10.0, -5.0, psi, v, 0.0]), dt)
    assert x[0] == pytest.approx(10.0 + v * dt * math.sin(psi), abs=1e-9)
    assert x[1] == pytest.approx(-5.0 + v * dt * math.cos(psi), abs=1e-9)


@given(headings, st.floats(0.5, 5.0), st.floats(0.1, 1.0))
def test_a_full_turn_comes_back(psi, v, w):
    x0 = np.array([3.0, 4.0, psi, v, w])
    x = ctrv(x0, 2 * math.pi / w)
    assert x[:2] == pytest.approx(x0[:2], abs=1e-6)
    assert float(wrap_pi(x[2] - psi)) == pytest.approx(0.0, abs=1e-9)


@given(headings, speeds, dts, st.floats(-0.5, 0.5))
def test_small_turn_rates_approach_the_straight_line(psi, v, dt, sign):
    a = ctrv(np.array([0.0, 0.0, psi, v, 1e-5 * (1 if sign >= 0 else -1)]), dt)
    b = ctrv(np.array([0.0, 0.0, psi, v, 0.0]), dt)
    assert a[:2] == pytest.approx(b[:2], abs=1e-4)


@settings(max_examples=50)
@given(headings, st.floats(0.5, 5.0), dts)
def test_jacobian_of_the_straight_line(psi, v, dt):
    j = ctrv_jacobian(np.array([0.0, 0.0, psi, v, 0.0]), dt)
    assert j[0, 3] == pytest.approx(dt * math.sin(psi), abs=1e-5)       # d east / d speed
    assert j[1, 2] == pytest.approx(-v * dt * math.sin(psi), abs=1e-4)   # d north / d heading
    assert j[2, 4] == pytest.approx(dt, abs=1e-6)                        # d heading / d yaw rate


@settings(max_examples=100)
@given(headings, speeds, st.one_of(st.floats(-0.7, 0.7), st.floats(-2e-4, 2e-4)), dts)
def test_the_analytic_jacobian_matches_central_differences(psi, v, w, dt):
    x = np.array([3.0, -2.0, psi, v, w])
    assert np.allclose(ctrv_jacobian(x, dt), ctrv_jacobian_numeric(x, dt), atol=2e-5)


@given(headings, dts)
def test_process_noise_is_symmetric_positive_semidefinite(psi, dt):
    q = process_noise(np.array([0, 0, psi, 1, 0]), dt, 1.0, 0.5)
    assert np.allclose(q, q.T)
    assert np.linalg.eigvalsh(q).min() > -1e-12


def pos(t, e, n, sigma, sensor="vision", model=None, map_sigma=1.5):
    """A position-and-heading-free fix for the tests: a POSE with a wide heading sigma; ``model``:
    against that map model, whose placement sigma is ``map_sigma``."""
    return Measurement(sensor, Model.POSE, (e, n, 0.0), np.diag([sigma ** 2, sigma ** 2, 1e6]), t, t,
                       map_model=model, map_sigma_m=map_sigma if model is not None else 0.0)


def gps(t, e, n, sigma):
    return Measurement("gps", Model.GPS_POSITION, (e, n), np.eye(2) * sigma ** 2, t, t)


def heading(t, deg, sigma_deg):
    return Measurement("compass", Model.HEADING, (math.radians(deg),), [[math.radians(sigma_deg) ** 2]], t, t)


def _drive(f, rng, seconds=60.0, hz=1.0, speed=1.5, heading_deg=60.0, sigma=3.0, compass_sigma=3.0):
    """A straight drive with position fixes and compass headings at ``hz``."""
    psi = math.radians(heading_deg)
    f.initialise(0.0, 0.0, 0.0, 10.0)
    for k in range(int(seconds * hz) + 1):
        t = k / hz
        e, n = speed * t * math.sin(psi), speed * t * math.cos(psi)
        f.update(heading(t, heading_deg + rng.normal(0, compass_sigma), compass_sigma))
        f.update(pos(t, e + rng.normal(0, sigma), n + rng.normal(0, sigma), sigma))
    return e, n


def test_the_filter_beats_noisy_fixes_and_compass():
    """Over ten drives: the final fix is better than one fix (3 m per axis: 3.8 m mean radial
    error) and the heading better than one compass reading (3 deg: 2.4 deg mean); the 99 %
    gates reject about 1 % of good measurements, no more."""
    errs, head, rejected, n = [], [], 0, 0
    for seed in range(10):
        f = FusionFilter()
        e, nn = _drive(f, np.random.default_rng(seed))
        s = f.state_at(60.0)
        errs.append(math.hypot(s.east_m - e, s.north_m - nn))
        head.append(abs((s.heading_deg - 60.0 + 180) % 360 - 180))
        rejected += f.counts["vision_rejected"] + f.counts["compass_rejected"]
        n += f.counts["vision_accepted"] + f.counts["compass_accepted"] + rejected
        assert s.position_sigma_m < 2.0
    assert np.mean(errs) < 2.5
    assert np.mean(head) < 3.0 * math.sqrt(2 / math.pi)     # one compass reading's mean error, 2.39 deg
    assert rejected / n < 0.03


def test_a_jump_is_gated_and_counted():
    f = FusionFilter()
    e, n = _drive(f, np.random.default_rng(1))
    before = f.state_at(61.0)
    rejected = f.counts["vision_rejected"]
    res = f.update(pos(61.0, e + 50.0, n, 3.0))
    assert not res.accepted and res.nis > chi2_quantile(0.99, 3) and res.reason == "chi-square gate"
    assert f.counts["vision_rejected"] == rejected + 1
    after = f.state_at(61.0)
    assert np.allclose(after.x, before.x) and np.allclose(after.p, before.p)     # nothing moved


def test_headings_wrap_through_north():
    f = FusionFilter()
    f.initialise(0.0, 0.0, 0.0, 5.0, 359.0, 2.0)
    r = f.update(heading(0.1, 1.0, 2.0))
    assert r.accepted
    h = f.state_at(0.1).heading_deg
    assert min(h, 360 - h) < 2.0       # near north, not dragged to 180


def test_each_sensor_has_its_own_gate_computed_for_its_dof():
    cfg = FilterConfig(gate_vision=0.95, gate_gps=0.999)
    assert cfg.gate("vision", 3) == pytest.approx(7.815, abs=1e-3)
    assert cfg.gate("gps", 2) == pytest.approx(13.816, abs=1e-3)
    f = FusionFilter(cfg)
    f.initialise(0.0, 0.0, 0.0, 1.0)
    m = pos(0.0, 3.2, 0.0, 1.0)                  # NIS = 3.2^2 / 2 = 5.12 (east only): < 7.815
    assert f.test(m).nis == pytest.approx(5.12, rel=1e-3) and f.test(m).accepted
    strict = FusionFilter(FilterConfig(gate_vision=0.5))
    strict.initialise(0.0, 0.0, 0.0, 1.0)
    assert not strict.test(m).accepted           # the 50 % quantile for 3 dof is 2.37


@settings(max_examples=40, deadline=None)
@given(st.floats(0.5, 0.99999), st.integers(1, 12))
def test_chi2_quantile_inverts_its_cdf(p, dof):
    q = chi2_quantile(p, dof)
    assert chi2_cdf(q, dof) == pytest.approx(p, abs=1e-8)


@settings(max_examples=30, deadline=None)
@given(st.floats(0.5, 0.9999), st.integers(1, 10))
def test_chi2_quantile_matches_scipy(p, dof):
    scipy_stats = import_or_fail("scipy.stats", "DEV")
    assert chi2_quantile(p, dof) == pytest.approx(float(scipy_stats.chi2.ppf(p, dof)), rel=1e-7)


def _measurements(rng, n=40):
    """A drive's mixed measurements in time order: fixes, headings, speeds."""
    out = []
    for k in range(n):
        t = 0.1 * (k + 1) + rng.uniform(0, 0.05)
        kind = k % 3
        if kind == 0 and k % 2:                  # fixes against map models 0-3: slots taken and given up
            out.append(pos(t, 1.5 * t + rng.normal(0, 1), rng.normal(0, 1), 1.0, model=int(rng.integers(0, 4))))
        elif kind == 0:
            out.append(pos(t, 1.5 * t + rng.normal(0, 1), rng.normal(0, 1), 1.5))
        elif kind == 1:
            out.append(heading(t, 90 + rng.normal(0, 2), 2.0))
        else:
            out.append(Measurement("gps_speed", Model.SPEED, (1.5 + rng.normal(0, 0.1),), [[0.01]], t, t))
    return out


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.lists(st.integers(0, 39), min_size=1, max_size=8))
def test_late_measurements_are_applied_exactly(seed, delayed):
    """Measurements delivered late (within the horizon) give the same filter as all of them in
    time order: revert and replay is exact, not an approximation."""
    rng = np.random.default_rng(seed)
    ms = _measurements(rng)
    in_order = FusionFilter()
    in_order.initialise(0.0, 0.0, 0.0, 5.0, 90.0, 5.0)
    for m in ms:
        in_order.update(m)
    late = FusionFilter()
    late.initialise(0.0, 0.0, 0.0, 5.0, 90.0, 5.0)
    held = sorted(set(delayed))
    arrival = [m for i, m in enumerate(ms) if i not in held]
    for i in held:                               # each arrives up to 1 s after its time
        j = max(k for k, m in enumerate(arrival) if m.t_valid <= ms[i].t_valid + 1.0)
        arrival.insert(j + 1, ms[i])
    for m in arrival:
        late.update(m)
    a, b = in_order.state_at(5.0), late.state_at(5.0)
    assert np.allclose(a.x, b.x, atol=1e-9) and np.allclose(a.p, b.p, atol=1e-9)
    if any(arrival[k] is not ms[k] for k in range(len(ms))):
        assert late.counts["replayed"] > 0


def test_past_the_horizon_is_dropped_and_counted():
    f = FusionFilter(FilterConfig(history_s=1.5))
    f.initialise(0.0, 0.0, 0.0, 3.0)
    f.update(pos(10.0, 0.0, 0.0, 3.0))
    assert f.update(pos(9.0, 0.5, 0.0, 3.0)).late
    dropped = f.update(pos(8.0, 0.5, 0.0, 3.0))
    assert not dropped.accepted and dropped.reason == "too late"
    assert f.counts["vision_late_applied"] == 1 and f.counts["vision_too_late"] == 1


def test_a_vision_pose_updates_position_and_heading():
    f = FusionFilter()
    f.initialise(0.0, 0.0, 0.0, 50.0)
    m = Measurement("vision", Model.POSE, (12.0, -4.0, math.radians(350.0)),
                    np.diag([1.0, 1.0, math.radians(2.0) ** 2]), 0.0, 0.0)
    assert f.update(m).accepted
    s = f.state_at(0.0)
    assert s.east_m == pytest.approx(12.0, abs=0.1) and s.north_m == pytest.approx(-4.0, abs=0.1)
    assert abs((s.heading_deg - 350.0 + 180) % 360 - 180) < 1.0
    assert s.heading_sigma_deg < 2.1


def test_a_heading_reset_is_an_operation_replayed_in_time():
    f = FusionFilter()
    f.initialise(0.0, 0.0, 0.0, 2.0, 10.0, 3.0)
    f.update(pos(1.0, 0.2, 0.1, 1.0))
    f.update(pos(2.0, 0.3, 0.2, 1.0))
    assert f.reset_heading(1.5, 200.0, 2.0, "test")           # between the two fixes
    s = f.state_at(2.0)
    assert abs((s.heading_deg - 200.0 + 180) % 360 - 180) < 5.0
    assert f.counts["resets"] == 2 and f.counts["replayed"] >= 1
    with pytest.raises(ValueError):                            # the state is not writable from outside
        s.x[2] = 0.0


def test_state_at_reads_without_changing_the_filter():
    f = FusionFilter()
    _drive(f, np.random.default_rng(3), seconds=10)
    a = f.state_at(10.0)
    f.state_at(30.0)
    b = f.state_at(10.0)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.p, b.p) and f.t == 10.0


@settings(max_examples=30, deadline=None)
@given(headings, st.floats(0.0, 3.0), st.floats(-0.6, 0.6), st.floats(0.01, 1.5))
def test_the_filterpy_predict_is_f_p_ft_plus_q(psi, v, w, dt):
    """filterpy's predict with the transition's F and Q, checked by hand."""
    f = FusionFilter()
    f.initialise(0.0, 1.0, 2.0, 3.0, math.degrees(psi), 4.0)
    f.kf.x[3], f.kf.x[4] = v, w
    x0, p0 = f.kf.x.copy(), f.kf.P.copy()
    fj, q = transition_jacobian_and_noise(x0, dt, f.config)
    f.kf.advance(dt)
    assert np.allclose(f.kf.x, transition(x0, dt, f.config))
    assert np.allclose(f.kf.P, fj @ p0 @ fj.T + q)


@settings(max_examples=30, deadline=None)
@given(st.floats(0.01, 30.0), st.floats(1.0, 20.0))
def test_the_gps_scale_multiplies_the_bias_process_variance_only(dt, scale):
    """A learned GPS scale makes the bias wander that much more per step, so its steady variance is
    scale x gps_bias_sigma_m^2; nothing else in F or Q moves."""
    c = FilterConfig()
    x = np.array([1.0, 2.0, 0.3, 1.2, 0.05, 0.5, -0.5, 0.01])
    f1, q1 = transition_jacobian_and_noise(x, dt, c)
    fs, qs = transition_jacobian_and_noise(x, dt, c, scale)
    assert np.array_equal(f1, fs)
    bias = [5, 6]
    assert np.allclose(np.diag(qs)[bias], scale * np.diag(q1)[bias])
    rest = np.ones(len(x), bool)
    rest[bias] = False
    assert np.array_equal(qs[np.ix_(rest, rest)], q1[np.ix_(rest, rest)])
    phi = math.exp(-dt / c.gps_bias_tau_s)
    assert qs[5, 5] / (1 - phi * phi) == pytest.approx(scale * c.gps_bias_sigma_m ** 2)


def test_the_gps_scale_refuses_what_is_not_a_positive_number():
    f = FusionFilter()
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="gps_scale"):
            f.gps_scale = bad
    f.gps_scale = 2.5
    assert f.kf.gps_scale == 2.5


def test_a_measurement_refuses_a_bad_covariance():
    with pytest.raises(ValueError, match="positive definite"):
        Measurement("gps", Model.GPS_POSITION, (0.0, 0.0), [[1.0, 2.0], [2.0, 1.0]], 0.0, 0.0)
    with pytest.raises(ValueError, match="takes 2 values"):
        Measurement("gps", Model.GPS_POSITION, (0.0,), [[1.0]], 0.0, 0.0)
    m = gps(0.0, 1.0, 2.0, 3.0)
    with pytest.raises(ValueError):
        m.z[0] = 5.0


def test_a_vision_reset_keeps_the_motion_a_first_fix_starts_at_rest():
    f = FusionFilter()
    _drive(f, np.random.default_rng(4), seconds=20, speed=1.5)
    moving = f.state_at(20.0).speed_mps
    f.initialise(20.0, 5.0, 5.0, 1.0, 60.0, 2.0, reason="lost", keep_motion=True)
    assert f.state_at(20.0).speed_mps == pytest.approx(moving) and moving > 1.0
    g = FusionFilter()
    g.initialise(0.0, 5.0, 5.0, 1.0, keep_motion=True)        # nothing to keep: at rest
    assert g.state_at(0.0).speed_mps == 0.0


def test_every_model_observes_only_state_entries_and_wraps_every_heading_row():
    """Each row of H is 0/1 over the state's own entries, and every row that holds the
    heading is an angle row (a vision pose's heading once was not: a pose at 350 deg against a
    filter at -10 deg read as a 360 deg residual, and every fix on a westward leg failed the
    gate)."""
    from edge.fusion.measurements import HEADING, STATE_DIM
    for model in Model:
        h = model.h
        assert h.shape == (model.dim, STATE_DIM) and set(np.unique(h)) <= {0.0, 1.0}
        assert model.angle_rows == tuple(i for i in range(model.dim) if h[i, HEADING])


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 359.99))
def test_a_vision_pose_agreeing_with_the_filter_passes_at_any_heading(deg):
    f = FusionFilter()
    f.initialise(0.0, 0.0, 0.0, 2.0, deg, 2.0)
    m = Measurement("vision", Model.POSE, (0.0, 0.0, math.radians(deg % 360.0)),
                    np.diag([1.0, 1.0, math.radians(2.0) ** 2]), 0.0, 0.0)
    r = f.update(m)
    assert r.accepted and r.nis < 1e-6


def test_a_biased_compass_is_learnt_from_gps_course_and_the_heading_follows_the_course():
    """A compass 6 deg off while GPS course is right: the filter's compass bias goes to +6 deg
    and its heading to the course's; the track is not turned aside."""
    rng = np.random.default_rng(3)
    f = FusionFilter()
    f.initialise(0.0, 0.0, 0.0, 3.0, 96.0, 2.0)
    v = 1.5
    for k in range(1, 1201):                      # 120 s at 10 Hz
        t = k / 10.0
        f.update(heading(t, 96.0 + rng.normal(0, 1.0), 2.0))
        if k % 10 == 0:
            f.update(Measurement("gps_velocity", Model.GPS_VELOCITY, (v, math.radians(90.0 + rng.normal(0, 3.0))),
                                 np.diag([0.1 ** 2, math.radians(5.0) ** 2]), t, t))
            f.update(gps(t, v * t + rng.normal(0, 1.5), rng.normal(0, 1.5), 1.5))
    s = f.state_at(120.0)
    assert s.compass_bias_deg == pytest.approx(6.0, abs=1.5)
    assert abs(s.heading_deg - 90.0) < 1.5
    assert abs(s.north_m) < 3.0


def test_a_heading_from_the_compass_takes_the_learnt_bias_off():
    f = FusionFilter()
    f.initialise(0.0, 0.0, 0.0, 3.0, 96.0, 2.0)
    for k in range(1, 301):
        t = k / 10.0
        f.update(heading(t, 96.0, 2.0))
        f.update(Measurement("vision", Model.POSE, (0.0, 0.0, math.radians(90.0)),
                             np.diag([1.0, 1.0, math.radians(1.0) ** 2]), t, t))
    bias = f.state_at(30.0).compass_bias_deg
    assert bias == pytest.approx(6.0, abs=1.0)
    assert f.reset_heading(30.0, 96.0, 2.0, "test", from_compass=True)
    s = f.state_at(30.0)
    assert s.heading_deg == pytest.approx(96.0 - bias, abs=1e-6)
    assert s.heading_sigma_deg == pytest.approx(math.hypot(2.0, s.compass_bias_sigma_deg), rel=1e-6)
    assert np.linalg.eigvalsh(s.p).min() > -1e-12


def test_fixes_of_one_map_model_share_its_offset():
    """A hundred fixes against one map model (placement sigma 2 m) leave the position as unsure
    as that placement (they share its error), where as white noise they would claim 0.5 m; the
    next model's fixes 3 m away then move the filter there at once, not over a minute (issue 13)."""
    shared, white = FusionFilter(), FusionFilter()
    for f in (shared, white):
        f.initialise(0.0, 0.0, 0.0, 10.0)
    for k in range(100):
        shared.update(pos(0.1 * k, 0.0, 0.0, 0.5, model=7, map_sigma=2.0))
        white.update(pos(0.1 * k, 0.0, 0.0, math.hypot(0.5, 2.0)))
    assert 1.9 < shared.state_at(10.0).position_sigma_m < 2.1
    assert white.state_at(10.0).position_sigma_m < 0.6
    assert set(shared.map_models()) == {7} and shared.counts["map_offset_starts"] == 1
    for k in range(5):
        shared.update(pos(10.0 + 0.1 * k, 3.0, 0.0, 0.5, model=8, map_sigma=1.0))
        white.update(pos(10.0 + 0.1 * k, 3.0, 0.0, math.hypot(0.5, 1.0)))
    # 2 m against 1 m of placement: 80 % of the way, where the white filter has not moved 0.5 m
    assert shared.state_at(10.5).east_m == pytest.approx(3.0 * 4.0 / 5.0, abs=0.25)
    assert white.state_at(10.5).east_m < 0.5
    assert set(shared.map_models()) == {7, 8}


def test_the_least_recently_used_map_model_gives_its_slot_up():
    from edge.fusion.measurements import MAP_SLOTS

    f = FusionFilter()
    f.initialise(0.0, 0.0, 0.0, 10.0)
    for k in range(MAP_SLOTS + 1):
        f.update(pos(0.1 * k, 0.0, 0.0, 0.5, model=k))
    assert set(f.map_models()) == set(range(1, MAP_SLOTS + 1))
    assert f.counts["map_offset_starts"] == MAP_SLOTS + 1
    f.update(pos(1.0, 0.0, 0.0, 0.5, model=1))          # held: no new start
    assert f.counts["map_offset_starts"] == MAP_SLOTS + 1
    assert f.test(pos(1.1, 0.0, 0.0, 0.5, model=0)).accepted and f.counts["map_offset_starts"] == MAP_SLOTS + 1


def test_a_map_model_offset_needs_a_pose_and_its_placement():
    with pytest.raises(ValueError, match="map_sigma_m"):
        Measurement("vision", Model.POSE, (0.0, 0.0, 0.0), np.eye(3), 0.0, 0.0, map_model=1)
    with pytest.raises(ValueError, match="POSE"):
        Measurement("gps", Model.GPS_POSITION, (0.0, 0.0), np.eye(2), 0.0, 0.0, map_model=1, map_sigma_m=1.0)


def test_a_refused_fix_takes_no_slot_and_a_new_place_forgets_the_offsets():
    """A wild fix of a new map model, refused by the gate, leaves every slot as it was (it
    evicts no model's learnt offset); a position reset forgets the offsets, learnt against the
    place the filter has just lost."""
    from edge.fusion.measurements import MAP_SLOTS

    f = FusionFilter()
    f.initialise(0.0, 0.0, 0.0, 10.0)
    for k in range(MAP_SLOTS):
        for j in range(5):
            f.update(pos(0.5 * k + 0.1 * j, 0.5 * k, 0.0, 0.3, model=k, map_sigma=1.5))
    held = f.map_models()
    before = f.state_at(1.5)
    assert not f.update(pos(1.5, 500.0, 0.0, 0.3, model=99, map_sigma=1.5)).accepted
    now = f.map_models()                 # the same models and offsets (their walk 0.1 s on)
    assert set(now) == set(held) and f.counts["map_offset_starts"] == MAP_SLOTS
    assert all(now[k][:2] == held[k][:2] and now[k][2] == pytest.approx(held[k][2], rel=1e-3) for k in held)
    after = f.state_at(1.5)
    assert np.array_equal(after.x, before.x) and np.array_equal(after.p, before.p)
    f.initialise(2.0, 30.0, 0.0, 2.0, reason="re-anchor", keep_motion=True)
    assert f.map_models() == {}
    s = f.state_at(2.0)
    assert np.all(s.x[8:] == 0.0) and np.all(s.p[8:, :] == 0.0)
    f.update(pos(2.1, 30.0, 0.0, 0.3, model=0, map_sigma=1.5))   # model 0 starts afresh
    assert set(f.map_models()) == {0} and f.counts["map_offset_starts"] == MAP_SLOTS + 1
