"""The GPS health monitor's states and hysteresis."""

from hypothesis import given, settings
from hypothesis import strategies as st

from edge.fusion.gps_health import (
    DEGRADED,
    LOST,
    OK,
    SUSPECT,
    GpsEpoch,
    GpsHealth,
    HealthConfig,
)


def good(t):
    return GpsEpoch(t, 1, satellites=9, hdop=0.9, sigma_m=2.5, rmc_valid=True)


def test_it_starts_lost_and_needs_seconds_of_good_data():
    h = GpsHealth(HealthConfig(recover_s=5.0))
    assert h.state == LOST and not h.trusted
    for k in range(5):
        h.assess(good(float(k)))
    assert h.state == LOST                    # 4 s of good data: not yet
    h.assess(good(5.0))
    assert h.state == OK and h.trusted
    assert h.transitions[-1].new == OK and "for 5.0 s" in h.transitions[-1].reason


def _ok_monitor():
    h = GpsHealth(HealthConfig(recover_s=3.0))
    for k in range(4):
        h.assess(good(float(k)))
    assert h.state == OK
    return h


def test_worse_is_at_once_better_is_after_recover_s():
    h = _ok_monitor()
    h.assess(GpsEpoch(4.0, 1, satellites=9, hdop=7.0), nis=1.0)
    assert h.state == DEGRADED and "HDOP 7.0" in h.transitions[-1].reason
    for t in (5.0, 6.0, 7.0):
        h.assess(good(t), nis=1.0)
        assert h.state == DEGRADED            # hysteresis
    h.assess(good(8.0), nis=1.0)
    assert h.state == OK


def test_filter_innovations_and_vision_degrade_it():
    h = _ok_monitor()
    h.assess(good(4.0), nis=12.0)           # past the 99 % gate: one in a hundred good fixes
    assert h.state == OK
    h.assess(good(5.0), nis=12.5)           # and again: 24.5 over two fixes, past 99.99 % of chi2(4)
    assert h.state == DEGRADED and "inconsistent" in h.transitions[-1].reason
    h1 = _ok_monitor()
    h1.assess(good(4.0), nis=30.0)          # a large jump shows at once
    assert h1.state == DEGRADED
    h2 = _ok_monitor()
    h2.assess(good(4.0), vision_disagreement_sigma=6.0)
    assert h2.state == OK                   # one confident vision fix may be the wrong one
    h2.assess(good(5.0), vision_disagreement_sigma=5.0)
    assert h2.state == DEGRADED and "vision" in h2.transitions[-1].reason


def test_no_fix_dead_reckoning_and_silence_are_lost():
    h = _ok_monitor()
    h.assess(GpsEpoch(4.0, 0))
    assert h.state == LOST
    h = _ok_monitor()
    h.assess(GpsEpoch(4.0, 6, satellites=9, hdop=1.0))
    assert h.state == LOST and "dead reckoning" in h.transitions[-1].reason
    h = _ok_monitor()
    assert h.tick(4.5) == OK
    assert h.tick(6.5) == LOST and "no GPS epoch" in h.transitions[-1].reason


_DEFAULTS = HealthConfig()           # the product's own limits


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(_DEFAULTS.suspect_satellites, 20), st.floats(0.5, _DEFAULTS.hdop_suspect),
                          st.floats(0.5, _DEFAULTS.sigma_suspect_m)), min_size=10, max_size=60))
def test_good_data_never_raises_an_alarm(epochs):
    h = GpsHealth(HealthConfig(recover_s=0.0))
    for k, (sats, hdop, sigma) in enumerate(epochs):
        h.assess(GpsEpoch(float(k), 1, sats, hdop, sigma, True), nis=1.0)
        assert h.state == OK


def test_after_a_re_anchor_a_new_dispute_starts_its_own_clock():
    """Degraded on innovations, re-anchored (forget_innovations), then inconsistent again: the
    dispute's clock starts at the first new inconsistent fix, so the loop can re-anchor again
    (it once stayed None while the state stayed degraded, and the filter was stuck)."""
    h = _ok_monitor()
    h.assess(good(4.0), nis=40.0)
    assert h.state == DEGRADED and h.nis_degraded_since == 4.0
    h.assess(good(5.0), nis=40.0)
    assert h.nis_degraded_since == 4.0                  # the same dispute
    h.forget_innovations()
    assert h.nis_degraded_since is None and h.state == DEGRADED
    h.assess(good(6.0), nis=40.0)
    assert h.nis_degraded_since == 6.0
    h.assess(GpsEpoch(7.0, 1, satellites=9, hdop=7.0), nis=1.0)   # the receiver's own indicators now
    assert h.state == DEGRADED and h.nis_degraded_since is None


def test_a_dispute_while_the_receiver_doubts_itself_is_not_on_innovations_alone():
    """Inconsistent fixes while the receiver shows a marginal HDOP (a revealed multipath, not
    yet past the degraded limit): degraded, but not "on innovations alone", so the loop does not
    re-anchor on them; the clock starts only once the receiver's indicators are clean again.
    (On bu353s4-urban-canyon-s81 at 2 frames/s the loop once re-anchored 10 s into a revealed
    49 m jump whose HDOP read 3.2.)"""
    h = _ok_monitor()
    marginal = lambda t: GpsEpoch(t, 1, satellites=9, hdop=3.2, sigma_m=2.5, rmc_valid=True)  # noqa: E731
    h.assess(marginal(4.0), nis=40.0)
    assert h.state == DEGRADED and h.nis_degraded_since is None
    assert "HDOP 3.2" in h.transitions[-1].reason and "inconsistent" in h.transitions[-1].reason
    for t in (5.0, 6.0, 7.0):
        h.assess(marginal(t), nis=40.0)
        assert h.state == DEGRADED and h.nis_degraded_since is None
    h.assess(good(8.0), nis=40.0)                       # the receiver clean, the filter still disputes
    assert h.nis_degraded_since == 8.0
    h.assess(marginal(9.0), nis=40.0)                   # doubting itself again: no longer the filter alone
    assert h.nis_degraded_since is None


def _nis_drive(h, seconds, scale, rng, start=0.0):
    """Good epochs at 1 Hz from a receiver ``scale`` times noisier (in variance) than the filter's
    model of it, against a filter that applies the monitor's learned scale (as the loop does): each
    NIS a chi-square (2 dof) times ``scale / nis_scale``. Returns the times it was degraded."""
    flagged = []
    for k in range(int(seconds)):
        t = start + k
        h.assess(good(t), nis=float(scale / h.nis_scale * rng.chisquare(2)))
        if h.state == DEGRADED:
            flagged.append(t)
    return flagged


def test_a_receiver_noisier_than_its_preset_is_learned_and_raises_few_alarms():
    """Three times the variance the filter assumes: off, the NIS tests fire every few minutes;
    on (health.nis_adapt_tau_s), after its first minutes they fire about as seldom as on a
    matched receiver, and the scale it learned is near 3."""
    import numpy as np
    alarms = {}
    for tau in (0.0, 300.0):
        h = GpsHealth(HealthConfig(recover_s=3.0, nis_adapt_tau_s=tau))
        rng = np.random.default_rng(5)
        flagged = _nis_drive(h, 3600, 3.0, rng)
        alarms[tau] = sum(1 for a, b in zip([None] + flagged, flagged) if a is None or b - a > 1)
        if tau:
            assert 2.4 < h.nis_scale < 3.6
    assert alarms[0.0] > 30
    assert alarms[300.0] <= 6


def test_a_matched_receiver_keeps_its_tests_and_a_jump_still_shows():
    import numpy as np
    h = GpsHealth(HealthConfig(recover_s=3.0, nis_adapt_tau_s=300.0))
    rng = np.random.default_rng(6)
    _nis_drive(h, 1200, 1.0, rng)
    assert h.nis_scale == 1.0                         # inside the dead band: the tests as they were
    h.assess(good(1200.0), nis=60.0)                  # a jump: past the 99.99 % test at once
    assert h.state == DEGRADED


def test_the_scale_is_bounded_and_a_jump_on_a_noisy_receiver_still_shows():
    import numpy as np
    h = GpsHealth(HealthConfig(recover_s=3.0, nis_adapt_tau_s=300.0, nis_scale_max=4.0))
    rng = np.random.default_rng(7)
    _nis_drive(h, 1800, 10.0, rng)                    # far noisier than any preset: the scale stops at 4
    assert h.nis_scale == 4.0
    for k in range(5):                                # fixes as scattered as the adapted filter expects: trusted
        h.assess(good(1800.0 + k), nis=2.0)
    assert h.state == OK
    h.assess(good(1805.0), nis=40.0)                  # a jump past the 99.99 % test against the adapted filter
    assert h.state == DEGRADED


def test_the_first_fix_after_a_silence_does_not_move_the_scale_alone():
    import numpy as np
    h = GpsHealth(HealthConfig(recover_s=3.0, nis_adapt_tau_s=300.0))
    rng = np.random.default_rng(8)
    _nis_drive(h, 600, 1.0, rng)
    assert h.nis_scale == 1.0
    h.assess(good(720.0), nis=9.0)                    # 120 s without an epoch, then one wide fix
    assert h.nis_scale == 1.0


def test_on_in_the_shipped_configuration_and_off_the_monitor_is_as_it_was():
    assert GpsHealth().config.nis_adapt_tau_s == 300.0
    h = GpsHealth(HealthConfig(nis_adapt_tau_s=0.0))
    for k in range(60):
        h.assess(good(float(k)), nis=20.0)            # every fix past the 99.99 % test: off, nothing is learned
    assert h.nis_scale == 1.0 and h.state == DEGRADED
