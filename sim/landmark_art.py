"""What the paper's nine landmarks look like, drawn as RGBA textures.

Each drawing follows its real counterpart near Koganei in colour, shape and lettering:

* ``FamilyMart``: the convenience store's sign band, white with the green-over-blue
  stripes and the blue "FamilyMart" lettering.
* ``Lawson``: the blue (#0068B7) sign band with white "LAWSON" and the milk-can mark.
* ``CocaCola``: the front of a red Coca-Cola vending machine: white script, a window
  of bottles, the coin and selection panel.
* ``BicycleLane``: the blue lane marking on the asphalt with a white bicycle and arrow.
* ``NoTruck``: the round Japanese regulatory sign, red ring and slash over a black truck.
* ``Crossing``: the blue square pedestrian-crossing sign, white triangle, walking figure.
* ``TimesParking``: the yellow Times car park sign, black "Times" and a red "P".
* ``LawsonParking``: a blue square "P" sign with "LAWSON" beneath.
* ``RoadSign 1``: a blue direction sign with white arrows and place names.

``draw(cls, ppm, rng)`` returns the image at ``ppm`` pixels per metre of the landmark's
physical size (``SIZE_M``). Small variations (wear, fading, lettering position) come
from ``rng`` so that no two instances are pixel-identical.
"""

from __future__ import annotations

import cv2
import numpy as np

from .textures import speckle, value_noise

CLASSES = ("FamilyMart", "CocaCola", "BicycleLane", "NoTruck", "Crossing", "Lawson",
           "TimesParking", "LawsonParking", "RoadSign 1")
"""The paper's landmark classes, named exactly, in the paper's order."""

SIZE_M = {  # width, height of the landmark's face in metres
    "FamilyMart": (4.2, 0.9),
    "Lawson": (4.2, 0.9),
    "CocaCola": (1.0, 1.83),
    "BicycleLane": (1.2, 2.6),  # on the ground: across x along the road
    "NoTruck": (0.6, 0.6),
    "Crossing": (0.6, 0.6),
    "TimesParking": (1.1, 0.75),
    "LawsonParking": (0.8, 0.95),
    "RoadSign 1": (1.8, 1.1),
}

FM_GREEN, FM_BLUE = (0, 154, 68), (0, 94, 170)
LAWSON_BLUE = (0, 104, 183)
COKE_RED = (228, 30, 43)
SIGN_BLUE = (0, 90, 170)
SIGN_RED = (215, 25, 32)
TIMES_YELLOW = (255, 210, 0)

_FONT = cv2.FONT_HERSHEY_DUPLEX
_BOLD = cv2.FONT_HERSHEY_TRIPLEX
_SCRIPT = cv2.FONT_HERSHEY_SCRIPT_COMPLEX


def _canvas(w: int, h: int, color, alpha: int = 255) -> np.ndarray:
    img = np.zeros((h, w, 4), np.uint8)
    img[:] = (*color, alpha)
    return img


def _text(img, text, box, color, font=_FONT, thickness_scale=0.09):
    """Lettering fitted inside box = (x0, y0, x1, y1)."""
    x0, y0, x1, y1 = box
    bw, bh = x1 - x0, y1 - y0
    scale = 1.0
    (tw, th), _ = cv2.getTextSize(text, font, scale, 1)
    scale = min(bw / max(tw, 1), bh / max(th, 1)) * 0.95
    thick = max(int(bh * thickness_scale), 1)
    (tw, th), base = cv2.getTextSize(text, font, scale, thick)
    org = (x0 + (bw - tw) // 2, y0 + (bh + th) // 2)
    cv2.putText(img, text, org, font, scale, (*color, 255), thick, cv2.LINE_AA)


def _weather(img: np.ndarray, rng: np.random.Generator, amount: float = 0.12) -> np.ndarray:
    """Fading and grime, keeping the alpha channel."""
    h, w = img.shape[:2]
    grime = value_noise(h, w, rng, 3, 6)
    rgb = img[..., :3].astype(np.float32) * (1.0 - amount * grime[..., None])
    rgb = rgb * (1 - amount / 2) + 255 * amount / 2 * rng.random()
    out = img.copy()
    out[..., :3] = speckle(np.clip(rgb, 0, 255).astype(np.uint8), rng, 4)
    return out


def family_mart(w, h, rng):
    if h > 0.45 * w:  # the squarer pole sign: stripes on top, lettering below
        img = _canvas(w, h, (250, 250, 250))
        img[: int(h * 0.14)] = (*FM_GREEN, 255)
        img[int(h * 0.2): int(h * 0.3)] = (*FM_BLUE, 255)
        _text(img, "FamilyMart", (int(w * 0.06), int(h * 0.42), int(w * 0.94), int(h * 0.72)), FM_BLUE, _BOLD)
        img[-int(h * 0.12):] = (*FM_GREEN, 255)
        return img
    img = _canvas(w, h, (250, 250, 250))
    img[: int(h * 0.22)] = (*FM_GREEN, 255)
    img[int(h * 0.22): int(h * 0.3)] = (250, 250, 250, 255)
    img[int(h * 0.3): int(h * 0.38)] = (*FM_BLUE, 255)
    img[-int(h * 0.16):] = (*FM_GREEN, 255)
    _text(img, "FamilyMart", (int(w * 0.08), int(h * 0.42), int(w * 0.92), int(h * 0.82)), FM_BLUE, _BOLD)
    return img


def lawson(w, h, rng):
    if h > 0.45 * w:  # the squarer pole sign: the can above the lettering
        img = _canvas(w, h, LAWSON_BLUE)
        cv2.rectangle(img, (2, 2), (w - 3, h - 3), (255, 255, 255, 255), max(h // 30, 1))
        _milk_can(img, w // 2, int(h * 0.33), int(h * 0.22))
        _text(img, "LAWSON", (int(w * 0.1), int(h * 0.62), int(w * 0.9), int(h * 0.88)), (255, 255, 255), _BOLD)
        return img
    img = _canvas(w, h, LAWSON_BLUE)
    cv2.rectangle(img, (2, 2), (w - 3, h - 3), (255, 255, 255, 255), max(h // 25, 1))
    _milk_can(img, int(h * 0.55), h // 2, int(h * 0.32))
    _text(img, "LAWSON", (int(h * 1.1), int(h * 0.2), int(w * 0.95), int(h * 0.8)), (255, 255, 255), _BOLD)
    return img


def _milk_can(img, cx: int, cy: int, r: int) -> None:
    """Lawson's mark: a white milk can (body, shoulder, neck, lid) with a blue band."""
    white = (255, 255, 255, 255)
    body = np.array([[cx - r // 2, cy + r], [cx + r // 2, cy + r], [cx + r // 2, cy - r // 6],
                     [cx + r // 4, cy - r // 2], [cx + r // 4, cy - int(r * 0.8)], [cx - r // 4, cy - int(r * 0.8)],
                     [cx - r // 4, cy - r // 2], [cx - r // 2, cy - r // 6]], np.int32)
    cv2.fillPoly(img, [body], white, cv2.LINE_AA)
    cv2.rectangle(img, (cx - r // 3, cy - r), (cx + r // 3, cy - int(r * 0.82)), white, -1)
    cv2.rectangle(img, (cx - r // 2, cy + r // 8), (cx + r // 2, cy + int(r * 0.4)), (*LAWSON_BLUE, 255), -1)


def coca_cola(w, h, rng):
    img = _canvas(w, h, COKE_RED)
    # Display window of bottles.
    x0, x1, y0, y1 = int(w * 0.08), int(w * 0.92), int(h * 0.08), int(h * 0.5)
    img[y0:y1, x0:x1] = (235, 235, 230, 255)
    rows = 3
    for r in range(rows):
        yb = y0 + (r + 1) * (y1 - y0) // rows - 3
        for k in range(8):
            xb = x0 + 4 + k * (x1 - x0 - 8) // 8
            color = (200, 20, 30) if (k + r) % 3 else (40, 40, 40)
            cv2.rectangle(img, (xb, yb - (y1 - y0) // rows + 8), (xb + max((x1 - x0) // 14, 2), yb), (*color, 255), -1)
    # White dynamic ribbon and the script lettering.
    pts = np.array([[0, int(h * 0.66)], [w // 3, int(h * 0.6)], [2 * w // 3, int(h * 0.7)], [w, int(h * 0.62)]], np.int32)
    cv2.polylines(img, [pts], False, (255, 255, 255, 255), max(h // 80, 2), cv2.LINE_AA)
    _text(img, "Coca-Cola", (int(w * 0.06), int(h * 0.52), int(w * 0.94), int(h * 0.62)), (255, 255, 255), _SCRIPT, 0.12)
    # Selection buttons, coin slot, pickup bay.
    for k in range(6):
        cv2.circle(img, (int(w * (0.15 + k * 0.14)), int(h * 0.76)), max(w // 40, 2), (250, 250, 250, 255), -1)
    cv2.rectangle(img, (int(w * 0.7), int(h * 0.8)), (int(w * 0.85), int(h * 0.86)), (40, 40, 40, 255), -1)
    cv2.rectangle(img, (int(w * 0.15), int(h * 0.88)), (int(w * 0.85), int(h * 0.96)), (30, 30, 30, 255), -1)
    return img


def bicycle_lane(w, h, rng):
    """Top view, 'up' of the image is the direction of travel."""
    img = _canvas(w, h, (30, 110, 190))
    white = (245, 245, 245, 255)
    t = max(w // 25, 2)
    # Bicycle pictogram in the upper half.
    cy = int(h * 0.36)
    r = int(w * 0.17)
    cv2.circle(img, (int(w * 0.3), cy), r, white, t, cv2.LINE_AA)
    cv2.circle(img, (int(w * 0.72), cy), r, white, t, cv2.LINE_AA)
    frame = np.array([[int(w * 0.3), cy], [int(w * 0.46), int(cy - r * 1.1)], [int(w * 0.62), cy],
                      [int(w * 0.46), cy], [int(w * 0.3), cy]], np.int32)
    cv2.polylines(img, [frame], False, white, t, cv2.LINE_AA)
    cv2.line(img, (int(w * 0.62), cy), (int(w * 0.72), cy), white, t)
    cv2.line(img, (int(w * 0.46), int(cy - r * 1.1)), (int(w * 0.42), int(cy - r * 1.4)), white, t)
    # Arrow below pointing forward (up).
    ax = w // 2
    cv2.arrowedLine(img, (ax, int(h * 0.92)), (ax, int(h * 0.6)), white, max(w // 12, 3), tipLength=0.4)
    # Worn paint: holes in the alpha.
    wear = value_noise(h, w, rng, 4, 12) < 0.18
    img[wear, 3] = 0
    return img


def _round_sign(w, h):
    img = np.zeros((h, w, 4), np.uint8)
    c, r = (w // 2, h // 2), min(w, h) // 2 - 1
    return img, c, r


def no_truck(w, h, rng):
    img, c, r = _round_sign(w, h)
    cv2.circle(img, c, r, (*SIGN_RED, 255), -1, cv2.LINE_AA)
    cv2.circle(img, c, int(r * 0.8), (255, 255, 255, 255), -1, cv2.LINE_AA)
    black = (20, 20, 20, 255)
    # Truck silhouette: cab at the left, box body, wheels.
    cv2.rectangle(img, (int(c[0] - r * 0.15), int(c[1] - r * 0.3)), (int(c[0] + r * 0.55), int(c[1] + r * 0.2)), black, -1)
    cv2.rectangle(img, (int(c[0] - r * 0.5), int(c[1] - r * 0.1)), (int(c[0] - r * 0.17), int(c[1] + r * 0.2)), black, -1)
    for dx in (-0.35, 0.15, 0.4):
        cv2.circle(img, (int(c[0] + r * dx), int(c[1] + r * 0.27)), max(int(r * 0.1), 1), black, -1)
    # Red slash from upper left to lower right.
    d = int(r * 0.58)
    cv2.line(img, (c[0] - d, c[1] - d), (c[0] + d, c[1] + d), (*SIGN_RED, 255), max(int(r * 0.16), 2), cv2.LINE_AA)
    return img


def crossing(w, h, rng):
    img = _canvas(w, h, SIGN_BLUE)
    cv2.rectangle(img, (1, 1), (w - 2, h - 2), (255, 255, 255, 255), max(w // 30, 1))
    tri = np.array([[w // 2, int(h * 0.1)], [int(w * 0.9), int(h * 0.86)], [int(w * 0.1), int(h * 0.86)]], np.int32)
    cv2.fillPoly(img, [tri], (255, 255, 255, 255), cv2.LINE_AA)
    black = (20, 20, 20, 255)
    t = max(w // 30, 1)
    cv2.circle(img, (int(w * 0.52), int(h * 0.36)), max(w // 22, 2), black, -1)
    cv2.line(img, (int(w * 0.5), int(h * 0.42)), (int(w * 0.46), int(h * 0.6)), black, t * 2)
    cv2.line(img, (int(w * 0.46), int(h * 0.6)), (int(w * 0.38), int(h * 0.74)), black, t * 2)
    cv2.line(img, (int(w * 0.46), int(h * 0.6)), (int(w * 0.56), int(h * 0.74)), black, t * 2)
    cv2.line(img, (int(w * 0.49), int(h * 0.46)), (int(w * 0.6), int(h * 0.54)), black, t)
    for k in range(4):  # zebra stripes under the figure
        x = int(w * (0.28 + k * 0.13))
        cv2.rectangle(img, (x, int(h * 0.78)), (x + w // 16, int(h * 0.83)), black, -1)
    return img


def times_parking(w, h, rng):
    img = _canvas(w, h, TIMES_YELLOW)
    cv2.rectangle(img, (int(w * 0.05), int(h * 0.08)), (int(w * 0.3), int(h * 0.92)), (*SIGN_RED, 255), -1)
    _text(img, "P", (int(w * 0.07), int(h * 0.15), int(w * 0.28), int(h * 0.85)), (255, 255, 255), _BOLD, 0.14)
    _text(img, "Times", (int(w * 0.34), int(h * 0.2), int(w * 0.96), int(h * 0.8)), (25, 25, 25), _BOLD, 0.13)
    return img


def lawson_parking(w, h, rng):
    img = _canvas(w, h, LAWSON_BLUE)
    cv2.rectangle(img, (2, 2), (w - 3, h - 3), (255, 255, 255, 255), max(w // 30, 1))
    _text(img, "P", (int(w * 0.2), int(h * 0.06), int(w * 0.8), int(h * 0.7)), (255, 255, 255), _BOLD, 0.15)
    _text(img, "LAWSON", (int(w * 0.1), int(h * 0.74), int(w * 0.9), int(h * 0.92)), (255, 255, 255), _FONT, 0.1)
    return img


def road_sign_1(w, h, rng):
    img = _canvas(w, h, SIGN_BLUE)
    white = (255, 255, 255)
    cv2.rectangle(img, (2, 2), (w - 3, h - 3), (*white, 255), max(w // 60, 1))
    t = max(w // 30, 2)
    cv2.arrowedLine(img, (w // 2, int(h * 0.92)), (w // 2, int(h * 0.18)), (*white, 255), t, tipLength=0.12)
    cv2.arrowedLine(img, (w // 2, int(h * 0.6)), (int(w * 0.18), int(h * 0.6)), (*white, 255), t, tipLength=0.15)
    cv2.arrowedLine(img, (w // 2, int(h * 0.45)), (int(w * 0.82), int(h * 0.45)), (*white, 255), t, tipLength=0.15)
    _text(img, "Koganei", (int(w * 0.56), int(h * 0.08), int(w * 0.96), int(h * 0.2)), white)
    _text(img, "Mitaka", (int(w * 0.04), int(h * 0.66), int(w * 0.44), int(h * 0.78)), white)
    _text(img, "Fuchu", (int(w * 0.58), int(h * 0.5), int(w * 0.96), int(h * 0.62)), white)
    _text(img, "20", (int(w * 0.04), int(h * 0.1), int(w * 0.2), int(h * 0.26)), white)
    return img


_DRAW = {
    "FamilyMart": family_mart,
    "Lawson": lawson,
    "CocaCola": coca_cola,
    "BicycleLane": bicycle_lane,
    "NoTruck": no_truck,
    "Crossing": crossing,
    "TimesParking": times_parking,
    "LawsonParking": lawson_parking,
    "RoadSign 1": road_sign_1,
}


def draw(cls: str, ppm: float, rng: np.random.Generator, size_m: tuple[float, float] | None = None) -> np.ndarray:
    """The landmark as RGBA at ``ppm`` pixels per metre of its physical size (``SIZE_M``
    unless ``size_m`` gives another, e.g. the square pole version of a shop sign)."""
    w_m, h_m = size_m or SIZE_M[cls]
    w, h = max(int(round(w_m * ppm)), 8), max(int(round(h_m * ppm)), 8)
    return _weather(_DRAW[cls](w, h, rng), rng)
