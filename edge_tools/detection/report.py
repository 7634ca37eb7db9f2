"""Plots of a detector evaluation: precision-recall curves and example detections."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .metrics import class_curves


def plot_pr_curves(gts, dets, classes: list[str], path, thresholds=(0.5, 0.7), title: str = "",
                   method: str = "all-point") -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(thresholds), figsize=(5.5 * len(thresholds), 4.6), squeeze=False)
    for ax, t in zip(axes[0], thresholds):
        for c, cu in zip(classes, class_curves(gts, dets, len(classes), t)):
            if cu.n_gt == 0:
                continue
            r, p = cu.recall, cu.precision
            env = np.maximum.accumulate(p[::-1])[::-1] if len(p) else p
            ax.plot(np.concatenate(([0], r)), np.concatenate(([1], env)), lw=1.2,
                    label=f"{c} ({cu.ap(method):.3f})")
        ax.set_xlim(0, 1.01)
        ax.set_ylim(0, 1.01)
        ax.set_xlabel("recall")
        ax.set_ylabel("precision (interpolated)")
        ax.set_title(f"IoU {t}")
        ax.legend(fontsize=7, loc="lower left")
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def draw_examples(dataset, gts, dets, classes: list[str], path, n: int = 12, score_min: float = 0.5,
                  seed: int = 0) -> Path:
    """A sheet of ``n`` test images: ground truth in green, detections above ``score_min`` in
    red with class and score."""
    rng = np.random.default_rng(seed)
    idx = sorted(rng.choice(len(dataset.samples), min(n, len(dataset.samples)), replace=False))
    scaled = []
    for i in idx:
        img = cv2.imread(str(dataset.samples[i].image), cv2.IMREAD_COLOR)
        if img is None:
            raise OSError(f"{dataset.samples[i].image}: cannot read the image")
        scale = 320 / max(img.shape[1], 1)
        scaled.append((i, scale, cv2.resize(img, (320, max(1, round(img.shape[0] * scale))))))
    tile_h = min(480, max(im.shape[0] for _, _, im in scaled))
    tiles = []
    for i, scale, img in scaled:
        canvas = np.full((tile_h, 320, 3), 255, np.uint8)
        canvas[: min(tile_h, img.shape[0])] = img[:tile_h]
        for b in np.asarray(gts[i][0]).reshape(-1, 4) * scale:
            cv2.rectangle(canvas, (int(b[0]), int(b[1])), (int(b[2]), int(b[3])), (0, 200, 0), 1)
        boxes, scores, labels = dets[i]
        for b, s, l in zip(np.asarray(boxes).reshape(-1, 4) * scale, scores, labels):
            if s < score_min:
                continue
            cv2.rectangle(canvas, (int(b[0]), int(b[1])), (int(b[2]), int(b[3])), (0, 0, 230), 1)
            cv2.putText(canvas, f"{classes[int(l) - 1]} {s:.2f}", (int(b[0]), max(10, int(b[1]) - 2)),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.33, (0, 0, 230), 1, cv2.LINE_AA)
        tiles.append(canvas)
    while len(tiles) % 4:
        tiles.append(np.full((tile_h, 320, 3), 255, np.uint8))
    rows = [np.hstack(tiles[r:r + 4]) for r in range(0, len(tiles), 4)]
    cv2.imwrite(str(path), np.vstack(rows))
    return Path(path)
