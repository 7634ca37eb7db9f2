"""The jump vision measured (edge.loop.jump): the mean of its offsets, its sigma (the stated one
or the offsets' scatter, whichever is larger), and which later offsets it explains."""

import math

from hypothesis import given
from hypothesis import strategies as st

from edge.loop.jump import MeasuredJump

metres = st.floats(-80.0, 80.0, allow_nan=False)
sigmas = st.floats(0.1, 10.0, allow_nan=False)
offsets = st.lists(st.tuples(metres, metres, sigmas), min_size=1, max_size=60)


def _jump(points):
    j = MeasuredJump(since=10.0)
    for k, (e, n, s) in enumerate(points):
        j.add(10.0 + 0.2 * k, e, n, s)
    return j


@given(offsets)
def test_the_jump_is_the_mean_of_its_newest_offsets_and_explains_it(points):
    j = _jump(points)
    kept = points[-50:]
    me, mn = j.mean_m
    assert math.isclose(me, sum(p[0] for p in kept) / len(kept), abs_tol=1e-9)
    assert math.isclose(mn, sum(p[1] for p in kept) / len(kept), abs_tol=1e-9)
    assert j.newest_t == 10.0 + 0.2 * (len(points) - 1)
    assert j.explains(me, mn, 0.0, 0.001)


@given(offsets)
def test_its_sigma_is_never_below_what_the_offsets_state(points):
    j = _jump(points)
    kept = points[-50:]
    stated = math.sqrt(sum(p[2] ** 2 for p in kept) / len(kept))
    assert j.sigma_m >= stated - 1e-9


def test_a_wandering_jump_is_judged_by_its_scatter_and_a_far_offset_is_not_explained():
    """Offsets of 25 m that wander by 3 m per axis, each stated at 1 m: the jump's sigma is the
    scatter, so a fix 8 m from the mean (a wander) is still the jump within 3 sigmas, and one
    at the receiver's true place (25 m away) is not."""
    j = MeasuredJump(since=0.0)
    for k in range(20):
        j.add(0.2 * k, 20.0 + (3.0 if k % 2 else -3.0), 15.0 + (3.0 if k % 4 < 2 else -3.0), 1.0)
    assert math.isclose(j.magnitude_m, 25.0)
    assert math.isclose(j.sigma_m, 3.0)
    assert j.explains(20.0 + 6.0, 15.0 + 5.0, 1.5, 3.0)
    assert not j.explains(0.0, 0.0, 1.5, 3.0)
