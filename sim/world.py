"""The simulated world: two streets near Hosei University's Koganei campus.

Frames: a local ENU frame (metres east, north, up) around ``DATUM`` near Koganei,
Tokyo. Each area has its own street frame: ``u`` along the street (bearing
``Area.bearing_deg``, degrees clockwise from true north), ``v`` across it to the left
of ``+u``, origin at the area's centre. As in the paper, area 1 is 70 x 30 m and area 2
75 x 30 m, 250 m apart.

Each street has a road (|v| < 3.5 m) with lane markings and crossings, sidewalks to
|v| = 6.5 m, building facades from |v| = 7 m with windows, doors and shop fronts,
parking lots behind fences, trees, utility poles and parked cars; it continues 60 m
beyond each end of the area with generic buildings, so that no view ends in a void.

Everything visible is a textured rectangle (``Quad``) in ENU. The landmark instances
(``Landmark``) carry their class, position, size and facing; ``landmark_map()`` is the
survey that the geometric localizer will use.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field

import numpy as np

from edge.geodesy import Datum, enu_to_geodetic, local_to_geodetic
from edge.jsonfile import write_json

from . import landmark_art, textures
from .landmark_art import CLASSES, SIZE_M

DATUM = Datum(35.7100, 139.5230, 60.0)
ROAD_HALF_M = 3.5
SIDEWALK_OUTER_M = 6.5
FACADE_M = 7.0
EXTENSION_M = 60.0
PPM = {"facade": 36.0, "landmark": 160.0, "small": 80.0}  # texture pixels per metre


@dataclass(frozen=True)
class Area:
    name: str
    center_en: tuple[float, float]
    bearing_deg: float
    length_m: float
    width_m: float

    @property
    def along(self) -> np.ndarray:
        b = math.radians(self.bearing_deg)
        return np.array([math.sin(b), math.cos(b)])

    @property
    def left(self) -> np.ndarray:
        b = math.radians(self.bearing_deg)
        return np.array([-math.cos(b), math.sin(b)])

    def to_enu(self, u, v) -> np.ndarray:
        """Street (u, v) to ENU (east, north); arrays broadcast."""
        u, v = np.asarray(u, float), np.asarray(v, float)
        c = np.asarray(self.center_en)
        return c + u[..., None] * self.along + v[..., None] * self.left

    def to_local(self, east, north) -> tuple[np.ndarray, np.ndarray]:
        d = np.stack([np.asarray(east, float) - self.center_en[0], np.asarray(north, float) - self.center_en[1]], -1)
        return d @ self.along, d @ self.left

    def heading_of(self, direction_u: float) -> float:
        """Bearing (deg) of +u (direction_u=+1) or -u (-1) along this street."""
        return (self.bearing_deg + (0.0 if direction_u > 0 else 180.0)) % 360.0


AREAS = (
    Area("area1", (0.0, 0.0), 90.0, 70.0, 30.0),
    Area("area2", (150.0, 200.0), 35.0, 75.0, 30.0),  # 250 m from area 1
)


@dataclass
class Quad:
    """A textured rectangle: ``origin`` is its bottom-left corner seen from the front,
    ``ax`` runs along the texture's width, ``ay`` up its height (both ENU, metres);
    the front faces ``ax x ay``. Texture row 0 is the top edge."""

    origin: np.ndarray
    ax: np.ndarray
    ay: np.ndarray
    texture: str
    kind: str
    landmark: int | None = None  # index into World.landmarks
    two_sided: bool = True
    shadow: bool = False  # casts shadows onto the ground
    metal: bool = False  # disturbs the compass (vending machines, cars)
    area: str | None = None  # the street it belongs to

    @property
    def normal(self) -> np.ndarray:
        n = np.cross(self.ax, self.ay)
        return n / np.linalg.norm(n)

    @property
    def corners(self) -> np.ndarray:
        o, a, b = self.origin, self.ax, self.ay
        return np.array([o, o + a, o + a + b, o + b])

    @property
    def center(self) -> np.ndarray:
        return self.origin + (self.ax + self.ay) / 2


@dataclass
class Landmark:
    """A surveyed landmark: class, centre of its face (ENU, m), face size (m), the
    bearing its face looks toward (deg true; None for ground markings, which face up),
    how it is mounted, and its latitude/longitude."""

    id: int
    cls: str
    area: str
    east_m: float
    north_m: float
    up_m: float
    width_m: float
    height_m: float
    facing_deg: float | None
    mount: str
    two_sided: bool
    lat_deg: float = 0.0
    lon_deg: float = 0.0


@dataclass
class World:
    seed: int
    datum: Datum = DATUM
    areas: tuple[Area, ...] = AREAS
    quads: list[Quad] = field(default_factory=list)
    landmarks: list[Landmark] = field(default_factory=list)
    textures: dict[str, np.ndarray] = field(default_factory=dict)
    ground: dict[str, np.ndarray] = field(default_factory=dict)
    crossings: dict[str, list[float]] = field(default_factory=dict)
    people: list[str] = field(default_factory=list)  # texture names of pedestrian sprites
    car_sets: list[dict[str, str]] = field(default_factory=list)  # textures of passing cars
    lots: dict[str, list[tuple[float, float, float]]] = field(default_factory=dict)  # (side, u0, u1)

    def area(self, name: str) -> Area:
        return next(a for a in self.areas if a.name == name)

    def area_at(self, east: float, north: float) -> Area:
        """The area whose street a point is nearest to."""
        return min(self.areas, key=lambda a: math.dist(a.center_en, (east, north)))

    def landmark_map(self) -> dict:
        return {
            "datum": asdict(self.datum),
            "frame": "ENU metres from the datum; facing_deg: bearing the face looks toward, degrees "
                     "clockwise from true north (null: a ground marking, facing up)",
            "classes": list(CLASSES),
            "areas": [asdict(a) for a in self.areas],
            "landmarks": [asdict(lm) for lm in self.landmarks],
        }

    def write_landmark_map(self, path: str | os.PathLike) -> None:
        write_json(path, self.landmark_map(), indent=1)


# -- construction -----------------------------------------------------------------------


class _Builder:
    def __init__(self, world: World, rng: np.random.Generator):
        self.w, self.rng = world, rng
        self.area: Area | None = None

    def tex(self, name: str, image: np.ndarray) -> str:
        if name in self.w.textures:
            name = f"{name}#{len(self.w.textures)}"
        self.w.textures[name] = image
        return name

    def enu3(self, u: float, v: float, z: float) -> np.ndarray:
        e, n = self.area.to_enu(u, v)
        return np.array([e, n, z])

    def dir3(self, du: float, dv: float, dz: float = 0.0) -> np.ndarray:
        a, left = self.area.along, self.area.left
        return np.array([*(du * a + dv * left), dz])

    def add(self, quad: Quad) -> int:
        quad.area = self.area.name
        self.w.quads.append(quad)
        return len(self.w.quads) - 1

    def vertical(self, u0, v0, u1, v1, z0, height, texture, kind, **kw) -> int:
        """A vertical rectangle from (u0, v0) to (u1, v1), z0..z0+height; its front faces
        to the right of the direction from the first point to the second."""
        o = self.enu3(u0, v0, z0)
        ax = self.enu3(u1, v1, z0) - o
        ay = np.array([0.0, 0.0, height])
        return self.add(Quad(o, ax, ay, texture, kind, **kw))

    def box(self, u, v, width_u, depth_v, height, faces: dict[str, str], kind, metal=False, z0=0.0,
            landmark: int | None = None):
        """An axis-aligned box on the street frame; faces keyed 'u+', 'u-', 'v+', 'v-',
        'top'. Returns the indices of its quads by face."""
        hu, hv = width_u / 2, depth_v / 2
        out = {}
        spec = {  # (start, end): the face looks outwards, to the left of start->end
            "v-": ((u - hu, v - hv), (u + hu, v - hv)),
            "u+": ((u + hu, v - hv), (u + hu, v + hv)),
            "v+": ((u + hu, v + hv), (u - hu, v + hv)),
            "u-": ((u - hu, v + hv), (u - hu, v - hv)),
        }
        for face, ((a0, b0), (a1, b1)) in spec.items():
            if face in faces:
                # Counter-clockwise round the box; vertical() faces the right of start->end.
                out[face] = self.vertical(a0, b0, a1, b1, z0, height, faces[face], kind, two_sided=False,
                                          shadow=True, metal=metal, landmark=landmark)
        if "top" in faces:
            o = self.enu3(u - hu, v - hv, z0 + height)
            out["top"] = self.add(Quad(o, self.dir3(width_u, 0), self.dir3(0, depth_v), faces["top"], kind,
                                       two_sided=False, metal=metal, landmark=landmark))
        return out


def _facade_texture(b: _Builder, width: float, height: float, style: dict, shop: bool) -> np.ndarray:
    """A building front: wall material, floors of windows (plain rows, ribbon windows
    or apartment balconies), a ground floor with a door, a shop front or a roller
    shutter, often a small shop sign or awning, a parapet at the roofline."""
    ppm = PPM["facade"]
    rng = b.rng
    w, h = max(int(width * ppm), 8), max(int(height * ppm), 8)
    img = textures.wall(h, w, rng, style["color"], style["kind"], ppm)
    floor_h = 3.0
    floors = max(int(height // floor_h), 1)
    layout = rng.choice(["rows", "rows", "ribbon", "balcony"])
    win_w, win_h = rng.uniform(1.2, 1.9), rng.uniform(1.2, 1.6)
    n_win = max(int((width - 0.6) // (win_w + 0.8)), 1)
    xs = np.linspace(0.5, width - 0.5 - win_w, n_win) if n_win > 1 else [width / 2 - win_w / 2]

    def px(m):
        return int(round(m * ppm))

    for floor in range(1, floors):
        y_top = height - (floors - floor) * floor_h  # metres from the top of the texture
        y_win = y_top + 0.8
        if layout == "ribbon":
            y0 = px(y_win)
            strip = textures.window(px(win_h), max(w - px(1.0), 8), rng)
            img[y0:y0 + strip.shape[0], px(0.5):px(0.5) + strip.shape[1]] = strip
            continue
        for x in xs:
            if rng.random() < 0.06:
                continue
            ww, wh = px(win_w), px(win_h if layout == "rows" else 2.0)
            x0, y0 = px(x), px(y_win if layout == "rows" else y_top + 0.5)
            if y0 + wh > h or x0 + ww > w:
                continue
            img[y0:y0 + wh, x0:x0 + ww] = textures.window(wh, ww, rng)
            if layout == "rows":
                img[y0 + wh:y0 + wh + max(px(0.08), 1), max(x0 - 2, 0):x0 + ww + 2] = (200, 200, 195)
            if layout == "rows" and rng.random() < 0.25:  # an air-conditioner unit below
                ac = textures.tint(textures.value_noise(px(0.6), px(0.8), rng), (215, 215, 210), 0.06)
                ay0 = y0 + wh + px(0.3)
                if ay0 + ac.shape[0] < h and x0 + ac.shape[1] < w:
                    img[ay0:ay0 + ac.shape[0], x0:x0 + ac.shape[1]] = ac
        if layout == "balcony":  # a railing band across the floor
            y0 = px(y_top + 1.6)
            rail = textures.tint(textures.value_noise(px(1.1), w, rng), (190, 192, 195), 0.08)
            rail[:, ::max(px(0.12), 2)] = (120, 120, 125)
            img[y0:y0 + rail.shape[0]] = rail
    gh = px(2.7)
    ground = rng.choice(["door", "shop", "shutter"]) if not shop else "store"
    if ground == "store":
        margin = px(0.3)
        img[h - gh:, margin:w - margin] = textures.glass_front(gh, w - 2 * margin, rng)
    elif ground == "shop" and width > 4:
        margin = px(0.4)
        img[h - gh:, margin:w - margin] = textures.glass_front(gh, w - 2 * margin, rng)
        awning = np.array(rng.integers(30, 220, 3), np.float32)
        aw = textures.tint(textures.value_noise(px(0.5), w - 2 * margin, rng), awning, 0.1)
        aw[:, ::max(px(0.5), 2)] = np.clip(awning * 1.3, 0, 255)
        img[h - gh - px(0.5):h - gh, margin:w - margin] = aw
        _shop_sign(img, rng, margin, h - gh - px(1.3), w - 2 * margin, px(0.8))
    elif ground == "shutter" and width > 3:
        sw = min(px(3.2), w - px(0.6))
        x0 = px(0.3)
        shutter = textures.tint(textures.value_noise(gh - px(0.3), sw, rng), (165, 168, 170), 0.06)
        shutter[::max(px(0.06), 2)] = (120, 122, 125)
        img[h - gh + px(0.3):, x0:x0 + sw] = shutter
    else:
        dw, dh = px(0.95), px(2.1)
        x0 = px(rng.uniform(0.5, max(width - 1.5, 0.6)))
        img[h - dh:, x0:x0 + dw] = textures.door(dh, min(dw, w - x0), rng)
    img[:max(px(0.25), 2)] = np.clip(img[:max(px(0.25), 2)].astype(np.int16) - 45, 0, 255)  # parapet
    gutter = px(rng.uniform(0.1, width - 0.2))
    img[:, gutter:gutter + max(px(0.06), 1)] = (110, 110, 108)
    return img


def _shop_sign(img: np.ndarray, rng, x0: int, y0: int, width: int, height: int) -> None:
    """A generic shop sign (not a landmark): coloured board with random lettering."""
    if y0 < 0 or width < 10 or height < 6:
        return
    import cv2

    bg = tuple(int(c) for c in rng.integers(20, 240, 3))
    fg = tuple(255 - c for c in bg)
    board = np.zeros((height, width, 3), np.uint8)
    board[:] = bg
    letters = "".join(rng.choice(list("ABCDEFGHKMNRSTUWY")) for _ in range(int(rng.integers(3, 8))))
    scale = height / 30.0
    cv2.putText(board, letters, (4, int(height * 0.78)), cv2.FONT_HERSHEY_SIMPLEX, scale, fg,
                max(int(scale * 2), 1), cv2.LINE_AA)
    img[y0:y0 + height, x0:x0 + width] = board


_WALL_STYLES = (
    {"kind": "plaster", "color": (214, 206, 190)},
    {"kind": "plaster", "color": (232, 228, 218)},
    {"kind": "tile", "color": (176, 150, 126)},
    {"kind": "brick", "color": (150, 82, 60)},
    {"kind": "concrete", "color": (160, 160, 156)},
    {"kind": "tile", "color": (205, 200, 190)},
    {"kind": "plaster", "color": (190, 196, 200)},
)


def _buildings(b: _Builder, side: int, u_from: float, u_to: float, reserved: list[tuple[float, float, str]]):
    """Facades along one side (side=+1: v>0), skipping reserved (u0, u1, what) spans."""
    rng = b.rng
    u = u_from
    while u < u_to:
        hit = next((r for r in reserved if r[0] <= u < r[1]), None)
        if hit is not None:
            u = hit[1]
            continue
        nxt = min([r[0] for r in reserved if r[0] > u] + [u_to])
        width = min(rng.uniform(6.0, 15.0), nxt - u)
        if width < 2.0:
            u = nxt
            continue
        _one_building(b, side, u, u + width, rng.uniform(5.5, 14.0), shop=False)
        gap = rng.uniform(0.8, 2.5) if rng.random() < 0.3 else 0.0
        if gap > 0.5:  # an alley: a wall further back
            _back_wall(b, side, u + width, u + width + gap, 14.0)
        u += width + gap


def _one_building(b: _Builder, side: int, u0: float, u1: float, height: float, shop: bool, style=None):
    rng = b.rng
    style = style or _WALL_STYLES[int(rng.integers(len(_WALL_STYLES)))]
    v = side * (FACADE_M + rng.uniform(0.0, 0.8) * (not shop))
    tex = b.tex("facade", _facade_texture(b, u1 - u0, height, style, shop))
    # Front faces the street: for side +1 (v>0) it looks towards -v.
    if side > 0:
        b.vertical(u0, v, u1, v, 0.0, height, tex, "facade", shadow=True)
    else:
        b.vertical(u1, v, u0, v, 0.0, height, tex, "facade", shadow=True)
    # Side walls, seen along the street where a neighbour is lower or set back.
    depth = 9.0
    side_tex = b.tex("side", textures.wall(int(height * 12), int(depth * 12), rng, style["color"], "plaster"))
    far = v + side * depth
    for end, (a, c) in ((u0, (far, v)), (u1, (v, far))):
        if side > 0:
            b.vertical(end, a, end, c, 0.0, height, side_tex, "facade", shadow=True)
        else:
            b.vertical(end, c, end, a, 0.0, height, side_tex, "facade", shadow=True)
    return v


def _back_wall(b: _Builder, side: int, u0: float, u1: float, depth: float, height: float = 10.0):
    style = _WALL_STYLES[int(b.rng.integers(len(_WALL_STYLES)))]
    tex = b.tex("wall", _facade_texture(b, u1 - u0, height, style, False))
    v = side * depth
    if side > 0:
        b.vertical(u0, v, u1, v, 0.0, height, tex, "facade")
    else:
        b.vertical(u1, v, u0, v, 0.0, height, tex, "facade")


def _lot(b: _Builder, side: int, u0: float, u1: float):
    """A parking lot: a fence along the sidewalk with an entrance, buildings behind."""
    rng = b.rng
    fence_tex = b.tex("fence", textures.fence(int(1.6 * PPM["small"]), int(4 * PPM["small"]), rng))
    v = side * (SIDEWALK_OUTER_M + 0.3)
    entrance = (u0 + 1.0, u0 + 5.0)
    for a0, a1 in ((u0, entrance[0]), (entrance[1], u1)):
        if a1 - a0 > 0.3:
            if side > 0:
                b.vertical(a0, v, a1, v, 0.0, 1.6, fence_tex, "fence")
            else:
                b.vertical(a1, v, a0, v, 0.0, 1.6, fence_tex, "fence")
    _back_wall(b, side, u0, u1, 22.0)
    for k in range(int(rng.integers(1, 3))):  # cars parked in the lot
        _car(b, u0 + 6 + k * 3.0, side * 13.0, rng, across=True)
    b.w.lots.setdefault(b.area.name, []).append((side, u0, u1))


_CAR_COLORS = ((240, 240, 240), (30, 30, 35), (160, 165, 170), (170, 30, 35), (40, 70, 140), (200, 190, 170))


CAR_SIZE_M = (4.3, 1.7, 1.5)  # length, width, height


def _car_textures(b: _Builder, rng) -> dict[str, str]:
    color = _CAR_COLORS[int(rng.integers(len(_CAR_COLORS)))]
    length, width, height = CAR_SIZE_M
    ppm = PPM["small"]
    return {
        "side": b.tex("car", textures.car_side(int(height * ppm), int(length * ppm), rng, color)),
        "front": b.tex("car", textures.car_end(int(height * ppm), int(width * ppm), rng, color, True)),
        "back": b.tex("car", textures.car_end(int(height * ppm), int(width * ppm), rng, color, False)),
        "top": b.tex("car", textures.tint(textures.value_noise(8, 16, rng), color, 0.05)),
    }


def _car(b: _Builder, u: float, v: float, rng, across: bool = False):
    t = _car_textures(b, rng)
    length, width, height = CAR_SIZE_M
    if across:
        faces = {"u+": t["side"], "u-": t["side"], "v+": t["front"], "v-": t["back"], "top": t["top"]}
        return b.box(u, v, width, length, height, faces, "car", metal=True)
    faces = {"v+": t["side"], "v-": t["side"], "u+": t["front"], "u-": t["back"], "top": t["top"]}
    return b.box(u, v, length, width, height, faces, "car", metal=True)


def car_quads(world: World, area: Area, u: float, v: float, direction_u: float, car_set: int) -> list[Quad]:
    """Quads of a passing car (an occluder, not part of the world) on ``area``'s road."""
    t = world.car_sets[car_set % len(world.car_sets)]
    scratch = World(world.seed, textures=world.textures)
    b = _Builder(scratch, np.random.default_rng(0))
    b.area = area
    length, width, height = CAR_SIZE_M
    front, back = ("front", "back") if direction_u > 0 else ("back", "front")
    b.box(u, v, length, width, height, {"v+": t["side"], "v-": t["side"], "u+": t[front], "u-": t[back],
                                        "top": t["top"]}, "car", metal=True)
    return scratch.quads


def person_quad(world: World, east: float, north: float, camera_en, sprite: int, height_m: float = 1.7) -> Quad:
    """A pedestrian (an occluder): a sprite standing at (east, north), turned to the camera."""
    to_cam = np.array([camera_en[0] - east, camera_en[1] - north])
    to_cam /= max(np.linalg.norm(to_cam), 1e-6)
    width = height_m * 0.33
    ax = np.array([-to_cam[1], to_cam[0], 0.0]) * width  # front (ax x up) faces the camera
    origin = np.array([east, north, 0.0]) - ax / 2
    return Quad(origin, ax, np.array([0.0, 0.0, height_m]), world.people[sprite % len(world.people)], "person",
                shadow=True)


def _tree(b: _Builder, u: float, v: float):
    h = b.rng.uniform(4.5, 7.5)
    w = h * b.rng.uniform(0.55, 0.75)
    tex = b.tex("tree", textures.tree_sprite(int(h * 30), int(w * 30), b.rng))
    # Trees are drawn twice, crossed, so that they have volume from every side.
    b.vertical(u - w / 2, v, u + w / 2, v, 0.0, h, tex, "tree", shadow=True)
    b.vertical(u, v - w / 2, u, v + w / 2, 0.0, h, tex, "tree", shadow=True)


def _utility_pole(b: _Builder, u: float, v: float):
    tex = b.tex("pole", textures.pole(int(9 * 40), 12, b.rng))
    r = 0.15
    b.vertical(u - r, v, u + r, v, 0.0, 9.0, tex, "pole", shadow=True)
    b.vertical(u, v - r, u, v + r, 0.0, 9.0, tex, "pole", shadow=True)


def _sign_pole(b: _Builder, u: float, v: float, top: float):
    tex = b.tex("signpole", textures.pole(int(top * 40), 6, b.rng, (170, 172, 175)))
    r = 0.04
    b.vertical(u - r, v, u + r, v, 0.0, top, tex, "pole")
    b.vertical(u, v - r, u, v + r, 0.0, top, tex, "pole")


POLE_SIGN_SIZE_M = (2.0, 1.3)  # the tall roadside signs of the two convenience stores


def _landmark(b: _Builder, cls: str, u: float, v: float, z_center: float, facing_u: float, facing_v: float,
              mount: str, two_sided: bool = False) -> Landmark:
    """Place a landmark face centred at (u, v, z) looking along (facing_u, facing_v)."""
    size = POLE_SIGN_SIZE_M if mount == "pole" and cls in ("FamilyMart", "Lawson") else None
    w_m, h_m = size or SIZE_M[cls]
    lm_id = len(b.w.landmarks)
    art = b.tex(f"lm:{cls}", landmark_art.draw(cls, PPM["landmark"], b.rng, size))
    f = np.array([facing_u, facing_v], float)
    f /= np.linalg.norm(f)
    # The front faces the right of ax, so ax is the facing turned 90 degrees to the left:
    # in (u, v), with v to the left of u, that is (-f_v, f_u).
    ax_uv = np.array([-f[1], f[0]])
    start = np.array([u, v]) - ax_uv * w_m / 2
    end = start + ax_uv * w_m
    z0 = z_center - h_m / 2
    idx = b.vertical(start[0], start[1], end[0], end[1], z0, h_m, art, "sign", landmark=lm_id, two_sided=False)
    quad = b.w.quads[idx]
    if np.dot(quad.normal[:2], b.dir3(*f)[:2]) < 0:  # make sure it faces the right way
        quad.origin, quad.ax = quad.origin + quad.ax, -quad.ax
    if two_sided:
        back = Quad(quad.origin + quad.ax - quad.normal * 0.02, -quad.ax, quad.ay.copy(),
                    b.tex(f"lm:{cls}", landmark_art.draw(cls, PPM["landmark"], b.rng, size)), "sign",
                    landmark=lm_id, two_sided=False)
        b.add(back)
    else:
        back = Quad(quad.origin + quad.ax - quad.normal * 0.02, -quad.ax, quad.ay.copy(),
                    b.tex("signback", textures.sign_back(16, 16, b.rng)), "sign_back", two_sided=False)
        b.add(back)
    center = quad.center
    facing = math.degrees(math.atan2(quad.normal[0], quad.normal[1])) % 360.0
    lat, lon, _ = enu_to_geodetic(center[0], center[1], center[2], b.w.datum)
    lm = Landmark(lm_id, cls, b.area.name, float(center[0]), float(center[1]), float(center[2]), w_m, h_m,
                  round(facing, 3), mount, two_sided, float(lat), float(lon))
    b.w.landmarks.append(lm)
    return lm


def _ground_landmark(b: _Builder, cls: str, u: float, v: float, direction_u: float) -> Landmark:
    """A marking painted on the road: its texture's up points along direction_u."""
    w_m, h_m = SIZE_M[cls]
    lm_id = len(b.w.landmarks)
    art = b.tex(f"lm:{cls}", landmark_art.draw(cls, PPM["landmark"], b.rng))
    d = np.sign(direction_u)
    ay = b.dir3(d * h_m, 0.0)  # texture up along the travel direction
    ax = b.dir3(0.0, -d * w_m)  # to the right of travel
    center = b.enu3(u, v, 0.01)
    origin = center - ax / 2 - ay / 2
    b.add(Quad(origin, ax, ay, art, "ground_mark", landmark=lm_id, two_sided=False))
    lat, lon = local_to_geodetic(center[0], center[1], b.w.datum)
    lm = Landmark(lm_id, cls, b.area.name, float(center[0]), float(center[1]), 0.0, w_m, h_m, None, "ground",
                  False, float(lat), float(lon))
    b.w.landmarks.append(lm)
    return lm


# Each area's landmarks: (class, u, v, centre height, facing (du, dv), mount, two-sided)
LAYOUT = {
    "area1": {
        "store": ("FamilyMart", +1, -8.0, 4.0),  # (class, side, u0, u1) of the shop front
        "lots": [(-1, 5.0, 16.0)],
        "crossings": [25.0],
        "landmarks": [
            ("FamilyMart", -2.0, FACADE_M - 0.05, 3.5, (0, -1), "facade", False),
            ("FamilyMart", 6.0, 6.25, 5.0, (1, 0), "pole", True),
            ("CocaCola", -12.0, 6.55, 0.915, (0, -1), "box", False),
            ("CocaCola", 20.0, -6.55, 0.915, (0, 1), "box", False),
            ("NoTruck", -30.0, -6.0, 2.4, (-1, 0), "pole", False),
            ("Crossing", 23.0, 6.0, 2.6, (-1, 0), "pole", False),
            ("Crossing", 27.5, -6.0, 2.6, (1, 0), "pole", False),
            ("RoadSign 1", -15.0, -6.2, 3.4, (-1, 0), "pole", False),
            ("TimesParking", 5.5, -6.4, 2.3, (0, 1), "pole", False),
        ],
        "ground": [("BicycleLane", -20.0, 2.7, 1), ("BicycleLane", 10.0, 2.7, 1), ("BicycleLane", 0.0, -2.7, -1)],
    },
    "area2": {
        "store": ("Lawson", -1, -5.0, 8.0),
        "lots": [(-1, -20.0, -9.0), (1, 14.0, 26.0)],
        "crossings": [-30.0],
        "landmarks": [
            ("Lawson", 1.5, -(FACADE_M - 0.05), 3.5, (0, 1), "facade", False),
            ("Lawson", -8.0, -6.25, 5.0, (1, 0), "pole", True),
            ("LawsonParking", -9.5, -6.4, 2.4, (0, 1), "pole", False),
            ("LawsonParking", -19.5, -6.4, 2.4, (-1, 0), "pole", False),
            ("TimesParking", 14.5, 6.4, 2.3, (0, -1), "pole", False),
            ("CocaCola", 10.0, 6.55, 0.915, (0, -1), "box", False),
            ("NoTruck", 30.0, 6.0, 2.4, (1, 0), "pole", False),
            ("Crossing", -28.0, -6.0, 2.6, (-1, 0), "pole", False),
            ("RoadSign 1", 25.0, -6.2, 3.4, (-1, 0), "pole", False),
        ],
        "ground": [("BicycleLane", -25.0, 2.7, 1), ("BicycleLane", 20.0, -2.7, -1)],
    },
}


def _vending_machine(b: _Builder, lm: Landmark, u: float, v: float, facing_v: float):
    """The machine's body behind its front face (the landmark quad)."""
    rng = b.rng
    red = textures.tint(textures.value_noise(64, 32, rng), landmark_art.COKE_RED, 0.06)
    side = b.tex("vend", red)
    depth = 0.75
    vc = v - np.sign(facing_v) * (depth / 2 + 0.01)
    # The body is part of the landmark: a labeller boxes the whole machine.
    b.box(u, vc, 1.0, depth, 1.83, {"u+": side, "u-": side, "top": side}, "vending", metal=True, landmark=lm.id)


def build_world(seed: int = 0) -> World:
    """Build both areas deterministically from ``seed``."""
    rng = np.random.default_rng(seed)
    world = World(seed)
    b = _Builder(world, rng)
    for area in world.areas:
        b.area = area
        layout = LAYOUT[area.name]
        half = area.length_m / 2
        world.crossings[area.name] = list(layout["crossings"])
        store_cls, store_side, s0, s1 = layout["store"]
        reserved = {+1: [], -1: []}
        reserved[store_side].append((s0, s1, "store"))
        for side, u0, u1 in layout["lots"]:
            reserved[side].append((u0, u1, "lot"))
            _lot(b, side, u0, u1)
        _one_building(b, store_side, s0, s1, 7.5, shop=True, style={"kind": "plaster", "color": (238, 238, 234)})
        for side in (+1, -1):
            _buildings(b, side, -half - EXTENSION_M, half + EXTENSION_M, reserved[side])
        # Closing facades across the street far beyond each end.
        for end in (-1, +1):
            u = end * (half + EXTENSION_M + 2)
            tex = b.tex("facade", _facade_texture(b, 2 * FACADE_M + 6, 10.0, _WALL_STYLES[2], False))
            vv = FACADE_M + 3
            if end > 0:  # facing back down the street (-u)
                b.vertical(u, vv, u, -vv, 0.0, 10.0, tex, "facade")
            else:
                b.vertical(u, -vv, u, vv, 0.0, 10.0, tex, "facade")
        for cls, u, v, z, (fu, fv), mount, two in layout["landmarks"]:
            if mount == "pole":
                _sign_pole(b, u, v, z)
            lm = _landmark(b, cls, u, v, z, fu, fv, mount, two)
            if cls == "CocaCola":
                _vending_machine(b, lm, u, v, fv)
        for cls, u, v, d in layout["ground"]:
            _ground_landmark(b, cls, u, v, d)
        landmark_us = [area.to_local(lm.east_m, lm.north_m)[0] for lm in world.landmarks if lm.area == area.name]
        for side in (+1, -1):
            for u in np.arange(-half - EXTENSION_M + 6, half + EXTENSION_M, rng.uniform(13, 18)):
                if min(abs(u - lu) for lu in landmark_us) > 3.0 and not _in_lot(world, area, side, u):
                    _tree(b, u + rng.uniform(-1, 1), side * 5.8)
            for u in np.arange(-half - EXTENSION_M + 14, half + EXTENSION_M, 31.0):
                if min(abs(u - lu) for lu in landmark_us) > 2.0:
                    _utility_pole(b, u, side * 6.3)
        for _ in range(4):  # parked cars at the road edge
            u = rng.uniform(-half - 20, half + 20)
            side = rng.choice([-1, 1])
            if all(abs(u - lu) > 4 for lu in landmark_us):
                _car(b, u, side * 2.55, rng)
    world.ground = _ground_textures(rng)
    world.people = [b.tex("person", textures.person_sprite(128, 44, rng)) for _ in range(16)]
    world.car_sets = [_car_textures(b, rng) for _ in range(6)]
    return world


def _in_lot(world: World, area: Area, side: int, u: float) -> bool:
    return any(s == side and u0 - 1 <= u <= u1 + 1 for s, u0, u1 in world.lots.get(area.name, []))


def _ground_textures(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Ground materials, 20 x 20 m tiles at 40 px/m, sampled by street coordinates."""
    n = 800
    return {
        "asphalt": textures.asphalt(n, n, rng),
        "paving": textures.paving(n, n, rng, 24, (172, 166, 156)),
        "curb": textures.tint(textures.value_noise(n, n, rng, 4, 8), (195, 192, 185), 0.12),
        "gravel": textures.speckle(textures.tint(textures.value_noise(n, n, rng, 5, 10), (128, 120, 108), 0.3), rng, 20),
    }
