"""Training batches: images letterboxed to the model's input once and kept in memory, with
photometric jitter and a random zoom/shift (boxes follow; boxes left less than half visible
are dropped)."""

from __future__ import annotations

from collections import Counter

import cv2
import numpy as np
import torch

from edge_tools.detection.datasets import DetectionSet
from edge.detection.preprocess import letterbox, normalise


class CachedImages:
    """Every image of a data set at the model's input size (RGB uint8) with its boxes there."""

    def __init__(self, dataset: DetectionSet, width: int, height: int, progress=None):
        self.width, self.height = width, height
        self.images, self.boxes, self.labels = [], [], []
        for i, s in enumerate(dataset.samples):
            bgr = cv2.imread(str(s.image), cv2.IMREAD_COLOR)
            if bgr is None:
                raise OSError(f"{s.image}: cannot read the image")
            rgb, lb = letterbox(bgr, width, height)
            self.images.append(rgb)
            self.boxes.append(s.boxes * lb.scale)
            self.labels.append(s.labels)
            if progress and (i + 1) % 200 == 0:
                progress(f"  loaded {i + 1}/{len(dataset)} images")

    def __len__(self) -> int:
        return len(self.images)


def jitter(rgb: np.ndarray, boxes: np.ndarray, labels: np.ndarray, rng: np.random.Generator,
           zoom: float = 0.25, flip: bool = False):
    """A photometric jitter (brightness, contrast, saturation), half the time a zoom by up to
    ``zoom`` with a random shift, and with ``flip`` half the time a left-right mirror; returns
    the image, boxes and labels."""
    h, w = rgb.shape[:2]
    if flip and rng.random() < 0.5:
        rgb = rgb[:, ::-1]
        boxes = np.stack((w - boxes[:, 2], boxes[:, 1], w - boxes[:, 0], boxes[:, 3]), axis=1).astype(np.float32)
    img = rgb.astype(np.float32)
    img = img * rng.uniform(0.7, 1.3) + rng.uniform(-25, 25)
    grey = img.mean(axis=2, keepdims=True)
    img = grey + (img - grey) * rng.uniform(0.7, 1.3)
    img = np.clip(img, 0, 255).astype(np.uint8)
    if zoom > 0 and rng.random() < 0.5:
        s = rng.uniform(1 - zoom, 1 + zoom)
        tx = rng.uniform(min(0, w - w * s), max(0, w - w * s))
        ty = rng.uniform(min(0, h - h * s), max(0, h - h * s))
        m = np.array([[s, 0, tx], [0, s, ty]], np.float32)
        img = cv2.warpAffine(img, m, (w, h), flags=cv2.INTER_LINEAR, borderValue=(128, 128, 128))
        b = boxes * s + np.array([tx, ty, tx, ty], np.float32)
        area = np.prod(b[:, 2:] - b[:, :2], axis=1)
        b[:, 0::2] = np.clip(b[:, 0::2], 0, w)
        b[:, 1::2] = np.clip(b[:, 1::2], 0, h)
        kept = np.prod(np.clip(b[:, 2:] - b[:, :2], 0, None), axis=1)
        ok = (kept >= 0.5 * np.maximum(area, 1e-6)) & ((b[:, 2:] - b[:, :2]) >= 2).all(axis=1)
        boxes, labels = b[ok], labels[ok]
    return img, boxes, labels


def repeat_factors(labels: list[np.ndarray], threshold: float) -> np.ndarray:
    """How many times each image comes in an epoch under repeat-factor sampling (Gupta et al.,
    LVIS, 2019): a class seen in a fraction f of the images has r = max(1, sqrt(threshold / f)),
    an image the largest r of its classes, rounded to a whole number (at least 1) so that every
    epoch has the same length. ``threshold`` 0: every image once."""
    if threshold <= 0:
        return np.ones(len(labels), np.int64)
    present = [set(np.asarray(l).tolist()) for l in labels]
    counts = Counter(c for classes in present for c in classes)
    r_class = {c: max(1.0, np.sqrt(threshold / (n / len(labels)))) for c, n in counts.items()}
    return np.array([max(1, int(round(max((r_class[c] for c in classes), default=1.0)))) for classes in present],
                    np.int64)


def batches(cache: CachedImages, batch_size: int, mean, std, rng: np.random.Generator, augment: bool = True,
            zoom: float = 0.25, flip: bool = False, repeats: np.ndarray | None = None):
    """One epoch of (images (B, 3, H, W), targets) in a random order; ``repeats``: how many times
    each image comes (:func:`repeat_factors`; default once)."""
    index = np.arange(len(cache)) if repeats is None else np.repeat(np.arange(len(cache)), repeats)
    order = index[rng.permutation(len(index))]
    for start in range(0, len(order), batch_size):
        imgs, targets = [], []
        for i in order[start:start + batch_size]:
            rgb, boxes, labels = cache.images[i], cache.boxes[i], cache.labels[i]
            if augment:
                rgb, boxes, labels = jitter(rgb, boxes, labels, rng, zoom, flip)
            imgs.append(normalise(rgb, mean, std)[0])
            targets.append({"boxes": torch.from_numpy(np.asarray(boxes, np.float32).reshape(-1, 4)),
                            "labels": torch.from_numpy(np.asarray(labels, np.int64))})
        yield torch.from_numpy(np.stack(imgs)), targets
