"""The vision adapter: a fix against a map model hands the filter its own noise and names the
model whose offset carries the placement (issue 13); without one, or with ``vision.map_offsets``
off, the whole sigma is the fix's white noise."""

import math

import numpy as np
import pytest

from edge.adapters.vision import VisionAdapter
from edge.localization.suite import Estimate
from edge.loop.config import LoopConfig, config_from_dict


def _structure(sigma_m: float, model: int | None, placement: float | None) -> Estimate:
    return Estimate("structure", 35.7, 139.5, 97.6, 10.0, 20.0, 90.0, sigma_m, 1.0, source="structure", support=80,
                    map_model=model, map_sigma_m=placement)


def test_a_fix_against_a_map_model_keeps_only_its_own_noise_white():
    v = LoopConfig().vision
    total = math.hypot(0.8, 1.5)                     # the fix's own 0.8 m and its model's 1.5 m placement
    m = VisionAdapter(v).fix(_structure(total, 4, 1.5), 1.0, 1.1, None).measurement
    assert m.map_model == 4 and m.map_sigma_m == 1.5
    assert math.sqrt(m.r[0, 0]) == pytest.approx(max(0.8 * v.sigma_scale, v.min_sigma_m))


def test_without_a_model_or_with_map_offsets_off_the_whole_sigma_is_white():
    total = math.hypot(0.8, 1.5)
    v = LoopConfig().vision
    for cfg, est in ((v, _structure(total, None, None)),
                     (config_from_dict({"vision": {"map_offsets": False}}).vision, _structure(total, 4, 1.5))):
        m = VisionAdapter(cfg).fix(est, 1.0, 1.1, None).measurement
        assert m.map_model is None and m.map_sigma_m == 0.0
        assert math.sqrt(m.r[0, 0]) == pytest.approx(total * cfg.sigma_scale)
        assert np.array_equal(m.r, np.diag(np.diag(m.r)))


def test_the_placement_still_counts_against_max_sigma():
    """A fix whose placement alone is past ``vision.max_sigma_m`` (a one-pass map's 6 m) is not
    fused, however sharp its own solve."""
    fix = VisionAdapter(LoopConfig().vision).fix(_structure(math.hypot(0.5, 6.2), 0, 6.2), 1.0, 1.1, None)
    assert fix.measurement is None and fix.reason == "too uncertain"
