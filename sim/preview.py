"""Pictures of the simulator: a contact sheet of samples with their boxes, and a map."""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .landmark_art import CLASSES  # noqa: E402
from .world import World  # noqa: E402

CLASS_COLORS = {  # BGR for OpenCV drawing
    "FamilyMart": (68, 154, 0), "CocaCola": (43, 30, 228), "BicycleLane": (190, 110, 30),
    "NoTruck": (32, 25, 215), "Crossing": (170, 90, 0), "Lawson": (183, 104, 0),
    "TimesParking": (0, 210, 255), "LawsonParking": (255, 160, 60), "RoadSign 1": (255, 255, 255),
}


def contact_sheet(data_dir: str | os.PathLike, out_png: str | os.PathLike, n: int = 24, cols: int = 4,
                  seed: int = 0, scale: float = 1.5) -> None:
    """``n`` random images of a data set folder with their labelled boxes."""
    data = Path(data_dir)
    coco = json.loads((data / "annotations.json").read_text())
    names = {c["id"]: c["name"] for c in coco["categories"]}
    boxes: dict[int, list] = {}
    for a in coco["annotations"]:
        boxes.setdefault(a["image_id"], []).append(a)
    rng = np.random.default_rng(seed)
    # Make sure every class appears: one image per class first, then random ones.
    chosen: list[dict] = []
    for cls_id in sorted(names):
        with_cls = [im for im in coco["images"] if any(a["category_id"] == cls_id for a in boxes.get(im["id"], []))]
        if with_cls:
            chosen.append(with_cls[int(rng.integers(len(with_cls)))])
    rest = [im for im in coco["images"] if im not in chosen]
    chosen += [rest[i] for i in rng.permutation(len(rest))[: max(n - len(chosen), 0)]]
    tiles = []
    for im in chosen[:n]:
        img = cv2.imread(str(data / im["file_name"]))
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
        for a in boxes.get(im["id"], []):
            name = names[a["category_id"]]
            x, y, w, h = (v * scale for v in a["bbox"])
            color = CLASS_COLORS.get(name, (0, 255, 255))
            cv2.rectangle(img, (int(x), int(y)), (int(x + w), int(y + h)), (0, 0, 0), 3)
            cv2.rectangle(img, (int(x), int(y)), (int(x + w), int(y + h)), color, 2)
            ty = max(int(y) - 4, 12)
            cv2.putText(img, name, (int(x), ty), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(img, name, (int(x), ty), cv2.FONT_HERSHEY_SIMPLEX, 0.45, color, 1, cv2.LINE_AA)
        tiles.append(img)
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[i:i + cols]) for i in range(0, len(tiles), cols)]
    if not cv2.imwrite(str(out_png), np.vstack(rows)):
        raise OSError(f"cannot write {out_png}")


def world_map(world: World, out_png: str | os.PathLike, tracks: dict[str, np.ndarray] | None = None) -> None:
    """Both areas from above: facades, road, landmarks by class; optional ENU tracks
    (name -> (n, 2) east, north)."""
    fig, axes = plt.subplots(1, len(world.areas), figsize=(7 * len(world.areas), 6.5))
    markers = dict(zip(CLASSES, "osPvD^hX*", strict=True))
    for ax, area in zip(np.atleast_1d(axes), world.areas, strict=True):
        half = area.length_m / 2
        for v in (-3.5, 3.5):
            line = area.to_enu(np.array([-half - 20, half + 20]), np.array([v, v]))
            ax.plot(line[:, 0], line[:, 1], color="0.5", lw=1)
        outline = area.to_enu(np.array([-half, half, half, -half, -half]), np.array([-15, -15, 15, 15, -15]))
        ax.plot(outline[:, 0], outline[:, 1], "k--", lw=0.8, label=f"{area.name} {area.length_m:g} x {area.width_m:g} m")
        for q in world.quads:
            if q.area == area.name and q.kind == "facade":
                a, b = q.origin[:2], (q.origin + q.ax)[:2]
                ax.plot([a[0], b[0]], [a[1], b[1]], color="0.25", lw=1.5)
        for lm in world.landmarks:
            if lm.area != area.name:
                continue
            color = np.array(CLASS_COLORS[lm.cls][::-1]) / 255.0
            ax.scatter(lm.east_m, lm.north_m, marker=markers[lm.cls], s=70, color=color, edgecolor="k", zorder=5,
                       label=lm.cls)
            ax.annotate(f"{lm.id}", (lm.east_m, lm.north_m), fontsize=7, xytext=(3, 3), textcoords="offset points")
        for name, track in (tracks or {}).items():
            near = np.linalg.norm(np.asarray(track) - np.asarray(area.center_en), axis=1) < 80
            if near.any():
                ax.plot(track[near, 0], track[near, 1], lw=1.2, label=name)
        handles, labels = ax.get_legend_handles_labels()
        unique = dict(zip(labels, handles, strict=True))
        ax.legend(unique.values(), unique.keys(), fontsize=7, loc="upper left")
        c = np.asarray(area.center_en)
        ax.set_xlim(c[0] - 50, c[0] + 50)
        ax.set_ylim(c[1] - 50, c[1] + 50)
        ax.set_aspect("equal")
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.set_title(f"{area.name}: street bearing {area.bearing_deg:g} deg")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
