"""A fast ray-casting renderer for the street world, with exact landmark boxes.

Every pixel's ray is intersected with the ground plane and with the world's textured
rectangles (bounding-box limited, z-buffered, alpha-tested, mip-mapped); an id buffer
records which landmark each pixel shows. Light: sun and sky colours per condition,
Lambert shading of each surface, cast shadows on the ground (caster outlines projected
along the sun onto the ground), haze with distance, rain. Sensor: exposure, white
balance, motion blur, noise, JPEG compression.

Ground-truth boxes ([x, y, w, h], pixels, continuous coordinates from the top-left
corner of the image): the projection of the landmark's faces that show (a sign's face;
the whole body of a vending machine), clipped to the image. A landmark is labelled only when
  * at least ``MIN_VISIBLE`` of the pixels its face would cover in the image are
    visible (not hidden by pedestrians, cars, trees, poles or other objects),
  * at least ``MIN_IN_FRAME`` of its projected box lies inside the image, and
  * the clipped box is at least ``MIN_BOX_PX`` pixels wide and high.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from .camera import CameraPose, Intrinsics, pixel_rays, project
from .world import FACADE_M, ROAD_HALF_M, SIDEWALK_OUTER_M, EXTENSION_M, Quad, World

MIN_VISIBLE = 0.5
MIN_IN_FRAME = 0.6
MIN_BOX_PX = 6.0
FAR_M = 250.0
GROUND_PPM = 40.0
MAX_LEVEL = 5


@dataclass
class Conditions:
    """Light, weather and sensor settings of one frame."""

    sky: str = "sun"  # sun, overcast, dusk
    sun_azimuth_deg: float = 160.0
    sun_elevation_deg: float = 40.0
    exposure: float = 1.0
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    visibility_m: float = 600.0
    rain: float = 0.0
    noise_sigma: float = 2.0
    blur_px: float = 0.0
    blur_angle_deg: float = 0.0
    jpeg_quality: int = 90

    @classmethod
    def sample(cls, rng: np.random.Generator) -> "Conditions":
        sky = rng.choice(["sun", "sun", "overcast", "dusk"])
        if sky == "sun":
            elevation = rng.uniform(20, 65)
        elif sky == "dusk":
            elevation = rng.uniform(3, 12)
        else:
            elevation = rng.uniform(15, 55)
        rain = float(rng.uniform(0.3, 1.0)) if sky == "overcast" and rng.random() < 0.35 else 0.0
        return cls(
            sky=str(sky),
            sun_azimuth_deg=float(rng.uniform(0, 360)),
            sun_elevation_deg=float(elevation),
            exposure=float(rng.uniform(0.8, 1.25)),
            white_balance=tuple(float(x) for x in rng.uniform(0.9, 1.1, 3)),
            visibility_m=float(rng.choice([900.0, 400.0, 150.0]) * rng.uniform(0.7, 1.3)),
            rain=rain,
            noise_sigma=float(rng.uniform(1.0, 5.0)),
            blur_px=float(rng.uniform(0, 3.0) if rng.random() < 0.5 else 0.0),
            blur_angle_deg=float(rng.uniform(-15, 15)),
            jpeg_quality=int(rng.integers(70, 96)),
        )

    @property
    def sun_vector(self) -> np.ndarray:
        az, el = math.radians(self.sun_azimuth_deg), math.radians(self.sun_elevation_deg)
        return np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)])

    def lights(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(sun colour, ambient colour, sky zenith, sky horizon), linear 0..1 RGB."""
        if self.sky == "sun":
            sun, amb = np.array([0.78, 0.75, 0.68]), np.array([0.36, 0.39, 0.46])
            zen, hor = np.array([0.30, 0.50, 0.85]), np.array([0.72, 0.82, 0.93])
        elif self.sky == "dusk":
            sun, amb = np.array([0.75, 0.48, 0.28]), np.array([0.26, 0.25, 0.33])
            zen, hor = np.array([0.18, 0.22, 0.42]), np.array([0.95, 0.62, 0.42])
        else:
            sun, amb = np.array([0.25, 0.25, 0.26]), np.array([0.62, 0.63, 0.66])
            zen, hor = np.array([0.62, 0.64, 0.68]), np.array([0.82, 0.83, 0.85])
        if self.rain:
            dim = 1.0 - 0.35 * self.rain
            sun, amb, zen, hor = sun * dim, amb * dim, zen * dim, hor * dim
        return sun, amb, zen, hor


@dataclass
class Box:
    landmark: int
    cls: str
    xywh: tuple[float, float, float, float]
    visible: float  # fraction of the face's in-image pixels that are visible
    in_frame: float  # fraction of the projected box inside the image
    distance_m: float


@dataclass
class Frame:
    image: np.ndarray  # RGB uint8, after the sensor model
    jpeg: bytes
    boxes: list[Box]
    landmark_ids: np.ndarray = field(repr=False)  # (H, W) int16: landmark id; -1 sky or ground; -2 other objects
    range_m: np.ndarray | None = field(default=None, repr=False)  # (H, W) float32: distance along each pixel
    # centre's ray to what it sees (inf: sky); for tests that need the scene's geometry


class Renderer:
    def __init__(self, world: World, intrinsics: Intrinsics | None = None):
        self.world = world
        self.intr = intrinsics or Intrinsics()
        self.rays_cam = pixel_rays(self.intr).astype(np.float32)
        self._pyramids: dict[str, list[np.ndarray]] = {}
        self._ground = {k: self._pyramid(v) for k, v in world.ground.items()}
        self._by_area = {a.name: [q for q in world.quads if q.area == a.name] for a in world.areas}
        self._geometry = {name: _QuadArrays(quads) for name, quads in self._by_area.items()}
        self._clouds = _cloud_panorama(np.random.default_rng(world.seed + 99))
        self._shadow_cache: dict = {}
        self._landmark_quads: dict[int, list[Quad]] = {}
        for q in world.quads:
            if q.landmark is not None:
                self._landmark_quads.setdefault(q.landmark, []).append(q)

    # -- textures --------------------------------------------------------------------

    @staticmethod
    def _pyramid(img: np.ndarray) -> list[np.ndarray]:
        levels = [img]
        while len(levels) <= MAX_LEVEL and min(levels[-1].shape[:2]) > 4:
            levels.append(cv2.pyrDown(levels[-1]))
        return levels

    def _levels(self, name: str) -> list[np.ndarray]:
        pyr = self._pyramids.get(name)
        if pyr is None:
            img = self.world.textures[name]
            if img.shape[2] == 3:
                img = np.dstack([img, np.full(img.shape[:2], 255, np.uint8)])
            pyr = self._pyramids[name] = self._pyramid(img)
        return pyr

    # -- the frame -------------------------------------------------------------------

    def render(self, pose: CameraPose, cond: Conditions, occluders: list[Quad] = (),
               rng: np.random.Generator | None = None) -> Frame:
        rng = rng or np.random.default_rng(0)
        intr = self.intr
        H, W = intr.height, intr.width
        R = pose.rotation().astype(np.float32)
        c = pose.position.astype(np.float32)
        D = self.rays_cam @ R.T  # (N, 3) rays in ENU
        N = H * W
        zbuf = np.full(N, np.inf, np.float32)
        albedo = np.zeros((N, 3), np.float32)
        direct = np.zeros(N, np.float32)  # share of sunlight received
        ident = np.full(N, -1, np.int32)
        sun_rgb, amb_rgb, zenith, horizon = cond.lights()
        sun = cond.sun_vector.astype(np.float32)

        area = self.world.area_at(float(c[0]), float(c[1]))
        self._ground_pass(area, c, D, zbuf, albedo, direct, sun, cond)
        coverage: dict[int, int] = {}
        # The world's geometry is prepared once; only the frame's occluders are new.
        for geometry in (self._geometry[area.name], _QuadArrays(list(occluders))):
            for i, bbox in geometry.visible(c, R, intr):
                self._quad_pass(geometry.quads[i], geometry.normals[i], bbox, c, D, zbuf, albedo, direct, ident,
                                sun, coverage)

        # Sky where nothing was hit.
        sky = ~np.isfinite(zbuf)
        elev = np.clip(D[:, 2], 0, 1)[:, None]
        sky_rgb = horizon * (1 - elev) + zenith * elev
        clouds = self._cloud_sample(D[sky])
        cloud_rgb = (np.array([0.95, 0.95, 0.97]) if cond.sky != "dusk" else np.array([0.9, 0.7, 0.6]))
        cover = 0.35 if cond.sky == "sun" else 0.8 if cond.sky == "overcast" else 0.5
        k = np.clip((clouds - (1 - cover)) * 2.5, 0, 1)[:, None]
        rgb = np.empty((N, 3), np.float32)
        rgb[sky] = sky_rgb[sky] * (1 - k) + cloud_rgb * k * (horizon.mean() + 0.2)
        lit = ~sky
        light = amb_rgb[None, :] + sun_rgb[None, :] * direct[lit, None]
        rgb[lit] = albedo[lit] * light
        # Haze: towards the horizon colour with distance.
        z = np.where(sky, FAR_M, zbuf)
        fog = (1.0 - np.exp(-z / cond.visibility_m))[:, None]
        rgb = rgb * (1 - fog) + horizon[None, :] * fog
        image = rgb.reshape(H, W, 3)
        image = self._sensor(image, cond, rng)
        ok, jpeg = cv2.imencode(".jpg", image[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(cond.jpeg_quality)])
        decoded = cv2.imdecode(jpeg, cv2.IMREAD_COLOR)[..., ::-1]
        ids = ident.reshape(H, W)
        boxes = self._boxes(pose, ids, coverage)
        return Frame(decoded.copy(), jpeg.tobytes(), boxes, ids.astype(np.int16), zbuf.reshape(H, W))

    # -- passes ----------------------------------------------------------------------

    def _ground_pass(self, area, c, D, zbuf, albedo, direct, sun, cond):
        down = D[:, 2] < -1e-4
        t = np.where(down, -c[2] / np.where(down, D[:, 2], -1.0), np.inf).astype(np.float32)
        t[t > FAR_M] = np.inf
        hit = np.isfinite(t)
        idx = np.nonzero(hit)[0]
        th = t[idx]
        p = c[None, :2] + th[:, None] * D[idx, :2]
        u, v = area.to_local(p[:, 0], p[:, 1])
        av = np.abs(v)
        footprint = th / self.intr.fx / np.maximum(-D[idx, 2], 0.02) * 0.5 + th / self.intr.fx * 0.5
        half = area.length_m / 2 + EXTENSION_M
        beyond = np.abs(u) > half
        lot = np.zeros(len(u), bool)
        for side, u0, u1 in self.world.lots.get(area.name, []):
            lot |= (np.sign(v) == side) & (u >= u0) & (u <= u1) & (av > SIDEWALK_OUTER_M) & (av < 22)
        material = np.full(len(u), 3, np.int8)  # 0 asphalt, 1 curb, 2 paving, 3 gravel
        material[av <= SIDEWALK_OUTER_M + 0.5] = 2
        material[(av > ROAD_HALF_M) & (av <= ROAD_HALF_M + 0.15)] = 1
        material[(av <= ROAD_HALF_M) | beyond | lot] = 0
        names = ("asphalt", "curb", "paving", "gravel")
        col = np.empty((len(u), 3), np.float32)
        level = np.clip(np.floor(np.log2(np.maximum(GROUND_PPM * footprint, 1.0))), 0, MAX_LEVEL).astype(np.int8)
        for m in range(4):
            pyr = self._ground[names[m]]
            for lv in np.unique(level[material == m]):
                sel = (material == m) & (level == lv)
                tex = pyr[min(lv, len(pyr) - 1)]
                scale = GROUND_PPM / (2 ** lv)
                ti = (np.floor(v[sel] * scale).astype(np.int64)) % tex.shape[0]
                tj = (np.floor(u[sel] * scale).astype(np.int64)) % tex.shape[1]
                col[sel] = tex[ti, tj, :3]
        col /= 255.0
        paint = _markings(u, v, footprint, self.world.crossings.get(area.name, []), beyond, lot)
        col = col * (1 - paint[:, None]) + np.array([0.92, 0.92, 0.9], np.float32) * paint[:, None]
        if cond.rain:  # wet asphalt is darker
            col *= (1 - 0.25 * cond.rain * (material == 0))[:, None]
        albedo[idx] = col
        zbuf[idx] = th
        shadow = self._shadow(area, u, v, sun) if cond.sky != "overcast" else 0.0
        direct[idx] = max(float(sun[2]), 0.0) * (1.0 - shadow)

    def _shadow(self, area, u: np.ndarray, v: np.ndarray, sun: np.ndarray) -> np.ndarray:
        """Fraction in shadow of ground points (street coordinates u, v), from a shadow
        map of the area: every caster's outline projected along the sun onto the ground,
        in the street frame at 0.12 m. Cached per area and sun direction."""
        if sun[2] <= 0.02:
            return np.ones(len(u), np.float32)
        res = 0.12
        half_u, half_v = area.length_m / 2 + EXTENSION_M + 5, 30.0
        key = (area.name, tuple(np.round(sun, 4)))
        mask = self._shadow_cache.get(key)
        if mask is None:
            mask = self._shadow_map(area, sun, res, half_u, half_v)
            if len(self._shadow_cache) > 8:
                self._shadow_cache.clear()
            self._shadow_cache[key] = mask
        iu = ((u + half_u) / res).astype(np.int64)
        iv = ((v + half_v) / res).astype(np.int64)
        inside = (iu >= 0) & (iu < mask.shape[1]) & (iv >= 0) & (iv < mask.shape[0])
        out = np.zeros(len(u), np.float32)
        out[inside] = mask[iv[inside], iu[inside]] / 255.0
        return out

    def _shadow_map(self, area, sun, res, half_u, half_v) -> np.ndarray:
        size = (int(2 * half_u / res) + 1, int(2 * half_v / res) + 1)
        mask = np.zeros((size[1], size[0]), np.uint8)
        flat = sun[:2] / sun[2]
        for q in self._by_area[area.name]:
            if not q.shadow:
                continue
            corners = q.corners
            ground = corners[:, :2] - corners[:, 2:3] * flat[None, :]
            gu, gv = area.to_local(ground[:, 0], ground[:, 1])
            pix = np.stack([(gu + half_u) / res, (gv + half_v) / res], -1).astype(np.float32)
            if q.kind in ("tree", "person"):
                tex = self._levels(q.texture)[2]
                th, tw = tex.shape[:2]
                src = np.float32([[0, th], [tw, th], [tw, 0], [0, 0]])
                hmat = cv2.getPerspectiveTransform(src, pix)
                alpha = cv2.warpPerspective(tex[..., 3], hmat, size, flags=cv2.INTER_NEAREST)
                np.maximum(mask, alpha, out=mask)
            else:
                cv2.fillConvexPoly(mask, np.round(pix).astype(np.int32), 255)
        return cv2.GaussianBlur(mask, (0, 0), 1.2)

    def _quad_pass(self, q: Quad, n, bbox, c, D, zbuf, albedo, direct, ident, sun, coverage):
        intr = self.intr
        to_cam = c - q.origin.astype(np.float32)
        facing = float(np.dot(n, to_cam))
        x0, y0, x1, y1 = bbox
        W = intr.width
        rows = np.arange(y0, y1)
        cols = np.arange(x0, x1)
        idx = (rows[:, None] * W + cols[None, :]).ravel()
        d = D[idx]
        denom = d @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (-(to_cam @ n)) / denom
        ok = (t > 0.05) & np.isfinite(t)
        if not ok.any():
            return
        idx, d, t = idx[ok], d[ok], t[ok]
        hit = c[None, :] + t[:, None] * d - q.origin[None, :]
        ax, ay = q.ax.astype(np.float32), q.ay.astype(np.float32)
        s = hit @ ax / float(ax @ ax)
        r = hit @ ay / float(ay @ ay)
        inside = (s >= 0) & (s < 1) & (r >= 0) & (r < 1)
        if not inside.any():
            return
        idx, t, s, r, d = idx[inside], t[inside], s[inside], r[inside], d[inside]
        pyr = self._levels(q.texture)
        base = pyr[0]
        texels_per_m = base.shape[1] / float(np.linalg.norm(ax))
        oblique = 1.0 / np.maximum(np.abs(d @ n), 0.15)
        level = np.clip(np.floor(np.log2(np.maximum(texels_per_m * t / intr.fx * oblique, 1.0))), 0,
                        len(pyr) - 1).astype(np.int8)
        rgba = np.empty((len(idx), 4), np.uint8)
        for lv in np.unique(level):
            sel = level == lv
            tex = pyr[lv]
            th, tw = tex.shape[:2]
            ti = np.minimum(((1.0 - r[sel]) * th).astype(np.int64), th - 1)
            tj = np.minimum((s[sel] * tw).astype(np.int64), tw - 1)
            rgba[sel] = tex[ti, tj]
        solid = rgba[:, 3] >= 128
        if q.landmark is not None:
            coverage[q.landmark] = coverage.get(q.landmark, 0) + int(solid.sum())
        win = solid & (t < zbuf[idx])
        if not win.any():
            return
        idx = idx[win]
        zbuf[idx] = t[win]
        albedo[idx] = rgba[win, :3] / 255.0
        n_eff = n if facing > 0 else -n
        if q.kind in ("tree", "person"):
            lambert = 0.55 * max(float(sun[2]), 0.0) + 0.15
        else:
            lambert = max(float(np.dot(n_eff, sun)), 0.0)
        direct[idx] = lambert
        ident[idx] = q.landmark if q.landmark is not None else -2

    def _cloud_sample(self, d: np.ndarray) -> np.ndarray:
        az = (np.arctan2(d[:, 0], d[:, 1]) / (2 * np.pi) + 0.5) * (self._clouds.shape[1] - 1)
        el = np.clip(d[:, 2], 0, 1) * (self._clouds.shape[0] - 1)
        return self._clouds[el.astype(np.int64), az.astype(np.int64)]

    def _sensor(self, image: np.ndarray, cond: Conditions, rng: np.random.Generator) -> np.ndarray:
        img = image * cond.exposure * np.asarray(cond.white_balance, np.float32)[None, None, :]
        img = np.maximum(img, 0.0)
        img = 1.25 * img / (1.0 + 0.25 * img)  # a soft shoulder instead of hard clipping
        img8 = np.power(np.clip(img, 0, 1), 1 / 1.1) * 255.0
        if cond.rain:
            streaks = np.zeros(img.shape[:2], np.float32)
            n = int(400 * cond.rain)
            ys, xs = rng.integers(0, img.shape[0], n), rng.integers(0, img.shape[1], n)
            for y, x in zip(ys, xs, strict=True):
                cv2.line(streaks, (int(x), int(y)), (int(x) - 2, int(y) + 9), 1.0, 1)
            streaks = cv2.GaussianBlur(streaks, (0, 0), 0.7)
            img8 = img8 * (1 - 0.25 * streaks[..., None]) + 200 * 0.25 * streaks[..., None]
        if cond.blur_px >= 1.0:
            k = int(round(cond.blur_px)) * 2 + 1
            kernel = np.zeros((k, k), np.float32)
            kernel[k // 2, :] = 1.0
            rot = cv2.getRotationMatrix2D((k / 2 - 0.5, k / 2 - 0.5), cond.blur_angle_deg, 1.0)
            kernel = cv2.warpAffine(kernel, rot, (k, k))
            kernel /= kernel.sum()
            img8 = cv2.filter2D(img8, -1, kernel)
        shot = rng.normal(0, 1, img8.shape).astype(np.float32) * np.sqrt(np.maximum(img8, 1.0)) * 0.25
        img8 = img8 + shot + rng.normal(0, cond.noise_sigma, img8.shape).astype(np.float32)
        return np.clip(img8, 0, 255).astype(np.uint8)

    def _boxes(self, pose: CameraPose, ids: np.ndarray, coverage: dict[int, int]) -> list[Box]:
        intr = self.intr
        visible_counts = np.bincount(ids[ids >= 0].ravel(), minlength=len(self.world.landmarks))
        boxes = []
        for lm_id, covered in coverage.items():
            if covered < 20:
                continue
            visible = visible_counts[lm_id] / covered
            if visible < MIN_VISIBLE:
                continue
            faces = self._facing_quads(lm_id, pose)
            corners = np.concatenate([q.corners for q in faces])
            px, depth = project(corners, pose, intr)
            if np.any(depth <= 0.05):
                continue
            x0, y0 = px.min(axis=0)
            x1, y1 = px.max(axis=0)
            full = max((x1 - x0) * (y1 - y0), 1e-6)
            cx0, cy0 = max(x0, 0.0), max(y0, 0.0)
            cx1, cy1 = min(x1, float(intr.width)), min(y1, float(intr.height))
            w, h = cx1 - cx0, cy1 - cy0
            if w < MIN_BOX_PX or h < MIN_BOX_PX:
                continue
            in_frame = w * h / full
            if in_frame < MIN_IN_FRAME:
                continue
            lm = self.world.landmarks[lm_id]
            dist = float(np.linalg.norm(faces[0].center - pose.position))
            boxes.append(Box(lm_id, lm.cls, (float(cx0), float(cy0), float(w), float(h)), float(visible),
                             float(in_frame), dist))
        return boxes

    def _facing_quads(self, lm_id: int, pose: CameraPose) -> list[Quad]:
        """The landmark's faces turned towards the camera: a sign's front (or, for a
        two-sided sign, whichever side shows), or the sides of a vending machine that
        show; its box covers them all, as a labeller boxes the whole machine."""
        mine = self._landmark_quads[lm_id]
        facing = [q for q in mine if float(np.dot(q.normal, pose.position - q.center)) > 0]
        return facing or [max(mine, key=lambda q: float(np.dot(q.normal, pose.position - q.center)))]


class _QuadArrays:
    """The geometry of a list of quads as arrays, for culling them all at once."""

    def __init__(self, quads: list[Quad]):
        self.quads = quads
        self.corners = np.array([q.corners for q in quads], np.float64).reshape(-1, 4, 3)
        self.normals = np.array([q.normal for q in quads], np.float32).reshape(-1, 3)
        self.origins = np.array([q.origin for q in quads], np.float32).reshape(-1, 3)
        self.one_sided = np.array([not q.two_sided for q in quads], bool)

    def visible(self, c: np.ndarray, R: np.ndarray, intr: Intrinsics):
        """(index, pixel bbox) of the quads that may show in the image."""
        if not len(self.quads):
            return
        facing = np.einsum("qi,qi->q", self.normals, c[None, :] - self.origins)
        cam = (self.corners - c[None, None, :]) @ R  # camera frame
        z = cam[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            px = intr.fx * cam[..., 0] / z + intr.cx
            py = intr.fy * cam[..., 1] / z + intr.cy
        ahead = np.all(z > 0.05, axis=1)
        some = np.any(z > 0.05, axis=1)
        keep = some & ~(self.one_sided & (facing <= 0))
        for i in np.nonzero(keep)[0]:
            if ahead[i]:
                x0, x1 = int(np.floor(px[i].min())), int(np.ceil(px[i].max()))
                y0, y1 = int(np.floor(py[i].min())), int(np.ceil(py[i].max()))
                x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, intr.width), min(y1, intr.height)
                if x1 <= x0 or y1 <= y0:
                    continue
            else:  # a corner behind the camera: the quad may cover anything
                x0, y0, x1, y1 = 0, 0, intr.width, intr.height
            yield int(i), (x0, y0, x1, y1)


def _markings(u, v, footprint, crossings, beyond, lot) -> np.ndarray:
    """White paint coverage (0..1) of lane lines, crossings and parking stalls."""

    def band(dist, half_width):
        return np.clip((half_width - np.abs(dist)) / np.maximum(footprint, 1e-3) + 0.5, 0, 1)

    av = np.abs(v)
    paint = np.zeros(len(u), np.float32)
    road = (av < ROAD_HALF_M) & ~beyond
    dash = (np.mod(u, 6.0) < 3.0)
    paint = np.maximum(paint, band(v, 0.075) * dash * road)
    paint = np.maximum(paint, band(av - 3.2, 0.075) * road)
    for uc in crossings:
        near = (np.abs(u - uc) < 2.0) & (av < 3.0)
        stripe = band(np.mod(v + 3.0, 0.9) - 0.225, 0.225)
        paint = np.maximum(paint, stripe * near)
        paint = np.maximum(paint, band(u - (uc - 2.6), 0.15) * (av < 3.0))  # stop line
    stalls = lot & (av > FACADE_M + 1.0) & (av < 13.0)
    paint = np.maximum(paint, band(np.mod(u, 2.5) - 1.25, 0.06) * stalls)
    return paint


def _cloud_panorama(rng: np.random.Generator) -> np.ndarray:
    from .textures import value_noise

    return value_noise(256, 1024, rng, 5, 8, 0.55)
