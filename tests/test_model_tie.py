"""Tying a map's structure-from-motion models together (edge_tools/mapping/tie.py): the bias a
model keeps, and the shifts that make overlapping models agree."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge_tools.mapping.tie import Link, averaged_bias_variance, placement_sigma_m, solve_shifts


def _average_variance_numerically(sigma, tau, span, n=801):
    t = np.linspace(0.0, span, n)
    w = np.full(n, 1.0)
    w[0] = w[-1] = 0.5                          # trapezoid weights
    w /= w.sum()
    cov = sigma ** 2 * np.exp(-np.abs(t[:, None] - t[None, :]) / tau)
    return float(w @ cov @ w)


@settings(max_examples=30, deadline=None, derandomize=True)
@given(st.floats(0.5, 10.0), st.floats(5.0, 200.0), st.floats(0.0, 600.0))
def test_the_averaged_bias_is_the_gauss_markov_double_integral(sigma, tau, span):
    got = averaged_bias_variance(sigma, tau, span)
    assert got == pytest.approx(_average_variance_numerically(sigma, tau, span), rel=2e-3, abs=1e-9)
    assert got <= sigma ** 2 * (1 + 1e-12)


def test_a_long_span_averages_and_an_instant_keeps_the_whole_bias():
    assert averaged_bias_variance(3.5, 60.0, 0.0) == pytest.approx(3.5 ** 2)
    assert averaged_bias_variance(3.5, 60.0, 60_000.0) == pytest.approx(3.5 ** 2 * 2 * 60 / 60_000, rel=2e-3)


def test_independent_drives_average_and_one_drive_does_not():
    t = np.array([0.0, 5.0, 10.0])
    one = placement_sigma_m(np.zeros(3, int), t, 3.5, 60.0)
    three = placement_sigma_m(np.repeat([0, 1, 2], 3), np.tile(t, 3), 3.5, 60.0)
    assert one == pytest.approx(math.sqrt(averaged_bias_variance(3.5, 60.0, 10.0)))
    assert three == pytest.approx(one / math.sqrt(3))


def test_without_links_nothing_moves():
    shifts, post = solve_shifts(np.array([1.0, 4.0]), [])
    assert np.all(shifts == 0) and post == pytest.approx([1.0, 4.0])


def test_a_loose_model_moves_onto_a_firm_one():
    # model 0 firm (0.5 m), model 1 loose (4 m); 1's keyframes are found 3 m east in 0's points
    shifts, post = solve_shifts(np.array([0.5, 4.0]), [Link(1, 0, (3.0, -1.0), 0.3, 10)])
    assert shifts[1] - shifts[0] == pytest.approx([3.0, -1.0], abs=0.05)
    assert np.hypot(*shifts[0]) < 0.1                  # the firm one hardly moves
    assert post[1] < 0.7 and post[0] <= 0.5


@settings(max_examples=20, deadline=None, derandomize=True)
@given(st.integers(0, 2 ** 31 - 1))
def test_tied_models_keep_less_bias_than_each_alone(seed):
    """Each model placed x + o_m (o_m: its bias, sigma_m); a link measures o_b - o_a with its
    sigma. The shifts take most of the loose models' biases off."""
    rng = np.random.default_rng(seed)
    sig = np.array([0.7] + [3.5] * 6)
    o = rng.normal(0.0, 1.0, (7, 2)) * sig[:, None]
    links = []
    for a in range(1, 7):                               # every loose model overlaps the firm one
        links.append(Link(a, 0, tuple(o[0] - o[a] + rng.normal(0, 0.3, 2)), 0.3, 10))
    shifts, post = solve_shifts(sig, links)
    before = np.hypot(*o[1:].T)
    after = np.hypot(*(o + shifts)[1:].T)
    assert np.all(post[1:] < 0.85)                      # about the firm one's sigma and the link's
    # the corrected error of each loose model is within a few of its posterior sigma
    assert np.all(after <= 4.0 * np.hypot(post[1:], 0.3) + 1e-9)
    assert after.mean() < before.mean() or before.mean() < 1.5
