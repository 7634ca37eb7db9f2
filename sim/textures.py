"""Procedural textures: asphalt, paving, walls, windows, foliage, people, cars.

Every function takes a ``numpy.random.Generator`` and returns ``uint8`` images (RGB, or
RGBA where the shape has holes). Sizes are in pixels; callers choose pixels per metre.
Nothing here is a flat colour: each material is a base tone modulated by multi-scale
value noise, with the structure of the real thing (tile joints, mortar, window frames).
"""

from __future__ import annotations

import cv2
import numpy as np


def value_noise(h: int, w: int, rng: np.random.Generator, octaves: int = 4, base_cells: int = 4,
                persistence: float = 0.5) -> np.ndarray:
    """Fractal value noise in [0, 1], float32, shape (h, w)."""
    out = np.zeros((h, w), np.float32)
    amp, total = 1.0, 0.0
    cells = base_cells
    for _ in range(octaves):
        grid = rng.random((max(cells * h // max(h, w), 2), max(cells * w // max(h, w), 2)), dtype=np.float32)
        out += amp * cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
        total += amp
        amp *= persistence
        cells *= 2
    out /= total
    return np.clip(out, 0.0, 1.0)


def tint(noise: np.ndarray, color, spread: float = 0.25) -> np.ndarray:
    """An RGB image of ``color`` (0-255) brightened and darkened by ``noise``."""
    gain = 1.0 + spread * (noise[..., None] * 2.0 - 1.0)
    return np.clip(np.asarray(color, np.float32) * gain, 0, 255).astype(np.uint8)


def speckle(img: np.ndarray, rng: np.random.Generator, amount: float = 12.0) -> np.ndarray:
    grain = rng.normal(0.0, amount, img.shape[:2])[..., None]
    return np.clip(img.astype(np.float32) + grain, 0, 255).astype(np.uint8)


def asphalt(h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    base = rng.uniform(70, 95)
    img = tint(value_noise(h, w, rng, 5, 6), (base, base, base * 1.03), 0.22)
    img = speckle(img, rng, 14)
    # Patches of repair and oil stains.
    for _ in range(max(1, h * w // 60000)):
        c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        axes = (int(rng.integers(w // 30 + 2, w // 8 + 3)), int(rng.integers(h // 30 + 2, h // 8 + 3)))
        shade = float(rng.uniform(-25, 15))
        overlay = img.astype(np.int16)
        mask = np.zeros((h, w), np.uint8)
        cv2.ellipse(mask, c, axes, float(rng.uniform(0, 180)), 0, 360, 255, -1)
        mask = cv2.GaussianBlur(mask, (0, 0), 3)
        img = np.clip(overlay + (mask[..., None] / 255.0 * shade), 0, 255).astype(np.uint8)
    return img


def paving(h: int, w: int, rng: np.random.Generator, tile_px: int = 24, color=(168, 160, 150)) -> np.ndarray:
    """Sidewalk tiles: per-tile tone variation, dark joints."""
    rows, cols = h // tile_px + 1, w // tile_px + 1
    tones = rng.uniform(0.85, 1.12, (rows, cols)).astype(np.float32)
    tile = cv2.resize(tones, (cols * tile_px, rows * tile_px), interpolation=cv2.INTER_NEAREST)[:h, :w]
    img = tint(value_noise(h, w, rng, 4, 8), color, 0.15).astype(np.float32) * tile[..., None]
    joints = np.zeros((h, w), bool)
    joints[::tile_px, :] = True
    joints[:, ::tile_px] = True
    img[joints] *= 0.55
    return speckle(np.clip(img, 0, 255).astype(np.uint8), rng, 6)


def wall(h: int, w: int, rng: np.random.Generator, color, kind: str = "plaster", ppm: float = 40.0) -> np.ndarray:
    """A wall material: 'plaster', 'brick', 'tile' or 'concrete'."""
    if kind == "brick":
        bh, bw = max(int(0.075 * ppm), 3), max(int(0.22 * ppm), 6)
        img = np.empty((h, w, 3), np.uint8)
        noise = value_noise(h, w, rng, 3, 10)
        base = tint(noise, color, 0.18).astype(np.float32)
        for r in range(0, h, bh):
            offset = (r // bh % 2) * bw // 2
            tones = rng.uniform(0.8, 1.15, w // bw + 2)
            for k, c in enumerate(range(-offset, w, bw)):
                base[r:r + bh, max(c, 0):c + bw] *= tones[k]
        base[::bh, :] = (185, 180, 170)
        for r in range(0, h, bh):
            offset = (r // bh % 2) * bw // 2
            base[r:r + bh, (np.arange(-offset, w, bw) % w)] = (185, 180, 170)
        img[:] = np.clip(base, 0, 255)
        return speckle(img, rng, 5)
    if kind == "tile":
        return paving(h, w, rng, max(int(0.12 * ppm), 4), color)
    spread = 0.12 if kind == "plaster" else 0.2
    img = tint(value_noise(h, w, rng, 5, 5), color, spread)
    # Streaks of rain dirt running down from the top.
    streaks = cv2.resize(rng.random((1, max(w // 6, 2)), dtype=np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    fade = np.linspace(1.0, 0.2, h, dtype=np.float32)[:, None]
    img = np.clip(img.astype(np.float32) * (1.0 - 0.12 * streaks * fade)[..., None], 0, 255).astype(np.uint8)
    return speckle(img, rng, 4 if kind == "plaster" else 8)


def window(h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """A window: frame, glass with a sky reflection gradient, sometimes curtains."""
    frame = np.array((rng.uniform(150, 230),) * 3)
    img = np.empty((h, w, 3), np.uint8)
    img[:] = frame
    fw = max(2, min(h, w) // 12)
    glass_top = np.array([rng.uniform(120, 190), rng.uniform(130, 190), rng.uniform(150, 210)])
    glass_bottom = glass_top * rng.uniform(0.35, 0.6)
    ramp = np.linspace(0, 1, h - 2 * fw, dtype=np.float32)[:, None, None]
    glass = glass_top * (1 - ramp) + glass_bottom * ramp
    img[fw:h - fw, fw:w - fw] = np.clip(glass + rng.normal(0, 6, (h - 2 * fw, w - 2 * fw, 3)), 0, 255)
    if rng.random() < 0.4:  # curtains
        cw = int((w - 2 * fw) * rng.uniform(0.2, 0.5))
        curtain = np.array([rng.uniform(180, 240), rng.uniform(170, 230), rng.uniform(150, 210)])
        img[fw:h - fw, fw:fw + cw] = curtain
    img[h // 2 - fw // 2:h // 2 + fw // 2 + 1, :] = frame  # transom
    return img


def glass_front(h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """A shop's glass front: bright interior, shelves, mullions."""
    img = tint(value_noise(h, w, rng, 3, 6), (225, 228, 220), 0.1)
    shelf_rows = rng.integers(3, 6)
    for k in range(1, shelf_rows):
        y = int(h * 0.25 + k * h * 0.6 / shelf_rows)
        img[y:y + max(h // 60, 1)] = (120, 110, 100)
        for x in range(0, w, max(w // 40, 3)):
            img[y - max(h // 25, 2):y, x:x + max(w // 80, 1)] = rng.integers(40, 240, 3)
    for x in np.linspace(0, w - 1, int(rng.integers(3, 6))).astype(int):
        img[:, max(x - 2, 0):x + 2] = (90, 95, 100)
    return img


def door(h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    color = rng.choice([(110, 80, 55), (60, 60, 65), (150, 150, 145), (85, 100, 80)])
    img = tint(value_noise(h, w, rng, 3, 4), color, 0.15)
    cv2.rectangle(img, (w // 8, h // 10), (w - w // 8, h // 2), tuple(int(c * 0.8) for c in color), max(w // 30, 1))
    cv2.circle(img, (int(w * 0.82), h // 2 + h // 10), max(w // 25, 1), (200, 190, 120), -1)
    return img


def tree_sprite(h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """A street tree (RGBA): trunk and a lumpy foliage crown."""
    img = np.zeros((h, w, 4), np.uint8)
    trunk_w = max(int(w * 0.08), 2)
    cx = w // 2
    img[int(h * 0.5):, cx - trunk_w // 2:cx + trunk_w // 2 + 1] = (80, 60, 45, 255)
    crown = np.zeros((h, w), np.float32)
    for _ in range(14):
        c = (int(cx + rng.normal(0, w * 0.15)), int(h * 0.35 + rng.normal(0, h * 0.1)))
        r = int(w * rng.uniform(0.15, 0.3))
        cv2.circle(crown, c, r, 1.0, -1)
    crown *= value_noise(h, w, rng, 4, 12) > 0.35
    green = np.array([rng.uniform(40, 80), rng.uniform(90, 140), rng.uniform(35, 70)])
    leaf = np.clip(green * (0.6 + 0.8 * value_noise(h, w, rng, 4, 16))[..., None], 0, 255)
    m = crown > 0.5
    img[m, :3] = leaf[m].astype(np.uint8)
    img[m, 3] = 255
    return img


def person_sprite(h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """A pedestrian seen from any side (RGBA): head, torso, legs, sometimes a bag."""
    img = np.zeros((h, w, 4), np.uint8)
    skin = (int(rng.uniform(150, 230)), int(rng.uniform(120, 190)), int(rng.uniform(100, 160)))
    shirt = tuple(int(c) for c in rng.integers(20, 235, 3))
    trousers = tuple(int(c) for c in rng.integers(15, 120, 3))
    cx = w // 2
    head_r = max(int(h * 0.065), 2)
    cv2.circle(img, (cx, head_r + 1), head_r, (*skin, 255), -1)
    if rng.random() < 0.7:  # dark hair over the top of the head
        cv2.ellipse(img, (cx, head_r + 1), (head_r, head_r), 0, 180, 360, (30, 25, 20, 255), -1)
    cv2.ellipse(img, (cx, int(h * 0.33)), (int(w * 0.36), int(h * 0.19)), 0, 0, 360, (*shirt, 255), -1)
    leg_w = max(int(w * 0.14), 1)
    stride = int(w * rng.uniform(0.0, 0.2))
    cv2.line(img, (cx - leg_w, int(h * 0.5)), (cx - leg_w - stride, h - 2), (*trousers, 255), leg_w * 2)
    cv2.line(img, (cx + leg_w, int(h * 0.5)), (cx + leg_w + stride, h - 2), (*trousers, 255), leg_w * 2)
    if rng.random() < 0.4:
        bag = tuple(int(c) for c in rng.integers(20, 200, 3))
        cv2.rectangle(img, (int(w * 0.72), int(h * 0.35)), (w - 1, int(h * 0.55)), (*bag, 255), -1)
    return img


def car_side(h: int, w: int, rng: np.random.Generator, color) -> np.ndarray:
    """A car's side (RGBA): body, windows, wheels; transparent above the roofline."""
    img = np.zeros((h, w, 4), np.uint8)
    body = tint(value_noise(h, w, rng, 2, 3), color, 0.08)
    img[int(h * 0.45):int(h * 0.88), :, :3] = body[int(h * 0.45):int(h * 0.88)]
    img[int(h * 0.45):int(h * 0.88), :, 3] = 255
    roof = np.array([[int(w * 0.22), int(h * 0.46)], [int(w * 0.32), int(h * 0.08)],
                     [int(w * 0.78), int(h * 0.08)], [int(w * 0.9), int(h * 0.46)]], np.int32)
    cv2.fillPoly(img, [roof], (*[int(c) for c in color], 255))
    glass = np.array([[int(w * 0.26), int(h * 0.44)], [int(w * 0.34), int(h * 0.14)],
                      [int(w * 0.76), int(h * 0.14)], [int(w * 0.86), int(h * 0.44)]], np.int32)
    cv2.fillPoly(img, [glass], (60, 70, 85, 255))
    cv2.line(img, (int(w * 0.55), int(h * 0.14)), (int(w * 0.55), int(h * 0.45)), (*[int(c) for c in color], 255), 3)
    for x in (0.2, 0.8):
        cv2.circle(img, (int(w * x), int(h * 0.86)), int(h * 0.14), (25, 25, 25, 255), -1)
        cv2.circle(img, (int(w * x), int(h * 0.86)), int(h * 0.06), (150, 150, 150, 255), -1)
    return img


def car_end(h: int, w: int, rng: np.random.Generator, color, front: bool) -> np.ndarray:
    img = np.zeros((h, w, 4), np.uint8)
    img[int(h * 0.45):int(h * 0.92), :, :3] = color
    img[int(h * 0.45):int(h * 0.92), :, 3] = 255
    cv2.rectangle(img, (int(w * 0.12), int(h * 0.1)), (int(w * 0.88), int(h * 0.45)), (*[int(c) for c in color], 255), -1)
    cv2.rectangle(img, (int(w * 0.18), int(h * 0.14)), (int(w * 0.82), int(h * 0.44)), (60, 70, 85, 255), -1)
    lamp = (240, 240, 220) if front else (200, 30, 30)
    for x in (0.12, 0.78):
        cv2.rectangle(img, (int(w * x), int(h * 0.52)), (int(w * (x + 0.1)), int(h * 0.62)), (*lamp, 255), -1)
    cv2.rectangle(img, (int(w * 0.35), int(h * 0.66)), (int(w * 0.65), int(h * 0.76)), (230, 230, 230, 255), -1)
    return img


def fence(h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """A mesh fence (RGBA): posts and a diagonal wire grid."""
    img = np.zeros((h, w, 4), np.uint8)
    color = (int(rng.uniform(90, 140)), int(rng.uniform(110, 150)), int(rng.uniform(90, 130)), 255)
    step = max(h // 12, 3)
    for k in range(-h, w + h, step):
        cv2.line(img, (k, 0), (k + h, h), color, 1)
        cv2.line(img, (k + h, 0), (k, h), color, 1)
    for x in range(0, w, max(w // 8, 6)):
        img[:, x:x + max(w // 120, 2)] = (80, 80, 80, 255)
    img[:max(h // 30, 2)] = (80, 80, 80, 255)
    return img


def pole(h: int, w: int, rng: np.random.Generator, color=(150, 148, 140)) -> np.ndarray:
    """A concrete or steel pole seen from the side: shaded cylinder."""
    shade = (0.65 + 0.45 * np.sin(np.linspace(0.2, np.pi - 0.2, w)))[None, :, None]
    img = np.broadcast_to(np.asarray(color, np.float32), (h, w, 3)) * shade
    img = img * (0.9 + 0.2 * value_noise(h, w, rng, 3, 6))[..., None]
    return np.clip(img, 0, 255).astype(np.uint8)


def sign_back(h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """The grey metal back of a sign."""
    return speckle(tint(value_noise(h, w, rng, 3, 4), (140, 142, 145), 0.08), rng, 4)
