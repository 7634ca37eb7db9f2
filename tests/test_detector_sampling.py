"""Repeat-factor sampling for the detector's training (``edge train detector --balance T``): a
rare class's images come more often an epoch, every image at least once, and the epoch keeps one
length so the schedule and a mid-epoch resume stay exact."""

from __future__ import annotations

import math

import numpy as np
from conftest import import_or_fail

import_or_fail("torch", "TRAIN", "the train extra (torch) is not installed")

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from edge_train.detection.data import batches, repeat_factors  # noqa: E402


def _labels(classes_per_image):
    return [np.asarray(c, np.int64) for c in classes_per_image]


def test_a_rare_class_repeats_by_the_square_root_of_its_rarity():
    # class 1 in every image, class 2 in 4 of 100, one image without boxes
    labels = _labels([[1]] * 95 + [[1, 2]] * 4 + [[]])
    r = repeat_factors(labels, threshold=0.16)
    assert r[:95].tolist() == [1] * 95                    # a common class: once
    assert r[95:99].tolist() == [2] * 4                   # sqrt(0.16 / 0.04) = 2
    assert r[99] == 1                                      # no boxes: once
    assert repeat_factors(labels, 0.0).tolist() == [1] * 100


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(st.integers(1, 5), max_size=4), min_size=1, max_size=60),
       st.floats(0.0, 1.0, allow_nan=False))
def test_every_image_comes_at_least_once_and_no_more_than_its_rarest_class_asks(classes, threshold):
    labels = _labels(classes)
    r = repeat_factors(labels, threshold)
    assert len(r) == len(labels) and (r >= 1).all()
    n = len(labels)
    for cls_of_image, k in zip(classes, r):
        if not cls_of_image or threshold == 0:
            assert k == 1
            continue
        rarest = min(sum(c in other for other in classes) for c in cls_of_image)
        assert k == max(1, round(max(1.0, math.sqrt(threshold / (rarest / n)))))


class _Cache:
    """Images of 8x8 grey with one box each, the label naming the image."""

    def __init__(self, n):
        self.images = [np.full((8, 8, 3), 128, np.uint8) for _ in range(n)]
        self.boxes = [np.array([[1.0, 1.0, 6.0, 6.0]], np.float32) for _ in range(n)]
        self.labels = [np.array([i + 1], np.int64) for i in range(n)]

    def __len__(self):
        return len(self.images)


def test_an_epoch_draws_each_image_as_often_as_its_repeat_factor():
    cache = _Cache(5)
    repeats = np.array([1, 3, 1, 2, 1])
    seen = [int(t["labels"][0]) - 1 for _, targets in batches(cache, 2, [0.5] * 3, [0.25] * 3,
                                                              np.random.default_rng(0), augment=False,
                                                              repeats=repeats) for t in targets]
    assert sorted(seen) == [0, 1, 1, 1, 2, 3, 3, 4]
    # without repeats the order is the one the trainer always drew (a resumed run depends on it)
    plain = [int(t["labels"][0]) - 1 for _, targets in batches(cache, 2, [0.5] * 3, [0.25] * 3,
                                                               np.random.default_rng(0), augment=False)
             for t in targets]
    assert plain == np.random.default_rng(0).permutation(5).tolist()


def test_train_refuses_a_balance_that_is_not_a_fraction(tmp_path):
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "edge_cli.main", "train", "detector", "--data", str(tmp_path),
                        "--name", "x", "--models", str(tmp_path), "--balance", "2"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "--balance 2" in r.stderr and "Traceback" not in r.stderr
    assert not list(tmp_path.iterdir())                   # refused before anything was written
