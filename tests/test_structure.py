"""Localization against a map's 3D points (edge.localization.structure): the PnP pose, its
covariance against the scatter of repeated solves, the refusals, and the map file."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.localization.structure import (SiftFeatures, StructureConfig, StructureLocalizer, StructureMap,
                                         camera_heading_deg, tilt_deg)

CAMERA = {"fx": 228.5, "fy": 228.5, "cx": 160.0, "cy": 120.0, "width": 320, "height": 240}
K = np.array([[228.5, 0, 160.0], [0, 228.5, 120.0], [0, 0, 1]])


def cam_from_world(heading_deg: float, pitch_deg: float = 0.0) -> np.ndarray:
    """World ENU to the camera (x right, y down, z forward) of a camera facing ``heading_deg``."""
    h, p = math.radians(heading_deg), math.radians(pitch_deg)
    fwd = np.array([math.sin(h) * math.cos(p), math.cos(h) * math.cos(p), math.sin(p)])
    right = np.array([math.cos(h), -math.sin(h), 0.0])
    down = np.cross(fwd, right)
    return np.vstack([right, down, fwd])


def street(rng, n=300):
    """Points on two facades either side of a street running north, 1-30 m ahead."""
    side = rng.choice([-6.0, 6.0], n)
    return np.column_stack([side + rng.normal(0, 0.2, n), rng.uniform(1, 40, n), rng.uniform(0, 6, n)])


def project(xyz, r, c):
    cam = (xyz - c) @ r.T
    front = cam[:, 2] > 0.5
    uv = cam[:, :2] / cam[:, 2:3] * K[0, 0] + K[:2, 2]
    inside = front & (uv[:, 0] > 0) & (uv[:, 0] < 320) & (uv[:, 1] > 0) & (uv[:, 1] < 240)
    return uv, inside


def structure_map(xyz, rng):
    desc = rng.integers(0, 256, (len(xyz), 128)).astype(np.uint8)
    return StructureMap.from_lists(xyz, desc, [np.arange(len(xyz))], [1.25]), desc


def north_view(seed: int, n: int = 200):
    """A camera 5 m south of the origin looking north at a street's facades: its rotation and
    centre, the points it sees in the image, and the map of them."""
    rng = np.random.default_rng(seed)
    xyz = street(rng, n)
    r, c = cam_from_world(0.0), np.array([0.0, -5.0, 1.25])
    uv, inside = project(xyz, r, c)
    smap, desc = structure_map(xyz[inside], rng)
    return rng, xyz, r, c, uv[inside], smap, desc


def test_heading_and_tilt_of_a_rotation():
    assert camera_heading_deg(cam_from_world(0.0)) == pytest.approx(0.0, abs=1e-9)
    assert camera_heading_deg(cam_from_world(90.0)) == pytest.approx(90.0)
    assert camera_heading_deg(cam_from_world(250.0)) == pytest.approx(250.0)
    pitch, roll = tilt_deg(cam_from_world(30.0, 5.0))
    assert pitch == pytest.approx(5.0) and roll == pytest.approx(0.0, abs=1e-9)


@settings(max_examples=20, deadline=None)
@given(st.floats(0, 360), st.floats(-20, 20), st.floats(-20, 20))
def test_the_pose_is_recovered(heading, east, north):
    rng = np.random.default_rng(1)
    xyz = street(rng) + [east, north, 0.0]
    # the camera 1.25 m up at (east, north - 5), turned toward the facades' points by heading
    r = cam_from_world(heading)
    c = np.array([east, north - 5.0, 1.25])
    xyz = c + (xyz - c) @ np.array([[math.cos(math.radians(-heading)), -math.sin(math.radians(-heading)), 0],
                                    [math.sin(math.radians(-heading)), math.cos(math.radians(-heading)), 0],
                                    [0, 0, 1]]).T
    uv, inside = project(xyz, r, c)
    smap, desc = structure_map(xyz[inside], rng)
    loc = StructureLocalizer(smap, CAMERA)
    fix = loc.solve(uv[inside].astype(np.float32) + rng.normal(0, 0.5, (inside.sum(), 2)).astype(np.float32),
                    desc, [0])
    assert fix is not None
    assert math.hypot(fix.east_m - c[0], fix.north_m - c[1]) < 0.3
    assert abs((fix.heading_deg - heading + 180) % 360 - 180) < 0.5
    assert fix.up_m == pytest.approx(1.25, abs=0.3)


def test_the_covariance_matches_the_scatter():
    """Over repeated pixel noise, (error)^T C^-1 (error) averages about 3 (east, north, heading)."""
    rng, _, _, c, uv, smap, desc = north_view(7)
    loc = StructureLocalizer(smap, CAMERA, StructureConfig(pixel_sigma_floor=0.0))
    nis = []
    for _ in range(60):
        fix = loc.solve((uv + rng.normal(0, 1.0, uv.shape)).astype(np.float32), desc, [0])
        assert fix is not None
        err = np.array([fix.east_m - c[0], fix.north_m - c[1], (fix.heading_deg + 180) % 360 - 180])
        nis.append(float(err @ np.linalg.solve(fix.covariance, err)))
    assert 2.0 < np.mean(nis) < 4.5


def test_refusals():
    rng, xyz, r, _, uv, smap, desc = north_view(3)
    loc = StructureLocalizer(smap, CAMERA)
    pts = uv.astype(np.float32)
    assert loc.solve(pts[:10], desc[:10], [0]) is None                   # too few features
    shuffled = rng.permutation(len(pts))
    assert loc.solve(pts[shuffled], desc, [0]) is None                   # matches with no geometry
    assert loc.solve(pts, desc, []) is None                              # no candidate keyframes
    # a camera 3 m up is no robot's: the keyframes' height says 1.25 m
    high = np.array([0.0, -5.0, 4.25])
    uv2, in2 = project(xyz, r, high)
    both = project(xyz, r, np.array([0.0, -5.0, 1.25]))[1] & in2
    smap2, desc2 = structure_map(xyz[both], rng)
    assert StructureLocalizer(smap2, CAMERA).solve(uv2[both].astype(np.float32), desc2, [0]) is None


def test_a_pose_is_judged_by_the_height_of_the_keyframes_that_see_its_inliers():
    """A real survey's heights wander metres along a street (its GPS altitude): a pose is checked
    against the keyframes its inliers were seen from, not the median of every candidate, so a
    prior wide enough to name the whole map does not refuse each end's pose by the middle's height
    (the real GoPro clip: 5 m of altitude over 13 m of walk). A pose far from its own keyframes'
    height is still refused."""
    rng = np.random.default_rng(5)
    xyz = street(rng, 200)
    r, c = cam_from_world(0.0), np.array([0.0, -5.0, 3.25])
    uv, inside = project(xyz, r, c)
    seen = xyz[inside]
    far = street(rng, 400) + [0.0, 200.0, 0.0]              # the rest of the street, seen by the others
    desc = rng.integers(0, 256, (len(seen) + len(far), 128)).astype(np.uint8)
    groups = [np.arange(len(seen))] + [len(seen) + np.arange(i * 100, (i + 1) * 100) for i in range(4)]
    smap = StructureMap.from_lists(np.vstack([seen, far]), desc, groups, [3.25, 0.25, 0.25, 0.25, 0.25])
    loc = StructureLocalizer(smap, CAMERA)
    pts = uv[inside].astype(np.float32)
    assert float(np.median(smap.keyframe_up_m)) == pytest.approx(0.25)     # every candidate's median
    fix = loc.solve(pts, desc[:len(seen)], [0, 1, 2, 3, 4])
    assert fix is not None and fix.up_m == pytest.approx(3.25, abs=0.3)
    assert loc.height_near(np.arange(len(seen)), np.arange(5)) == pytest.approx(3.25)
    # the same view, but the keyframes that see it were 3 m lower: no robot's pose
    low = StructureMap.from_lists(np.vstack([seen, far]), desc, groups, [0.25, 3.25, 3.25, 3.25, 3.25])
    assert StructureLocalizer(low, CAMERA).solve(pts, desc[:len(seen)], [0, 1, 2, 3, 4]) is None


def test_a_structure_with_its_own_distorted_camera_is_solved_with_it(tmp_path):
    """A map whose points were reconstructed with a refined, distorted camera (edge map build
    --refine-intrinsics) keeps that camera in its structure file, and the pose is solved with its
    distortion: the same pixels read through the map's pinhole camera fix nothing, or fix worse."""
    import cv2
    rng = np.random.default_rng(11)
    xyz = street(rng, 300)
    r, c = cam_from_world(0.0), np.array([0.0, -5.0, 1.25])
    dist = np.array([-0.25, 0.06, 0.0, 0.0, 0.0])
    cam = (xyz - c) @ r.T
    ahead = cam[:, 2] > 0.5
    uv, _ = cv2.projectPoints(xyz[ahead], cv2.Rodrigues(r)[0], (-r @ c).reshape(3, 1), K, dist)
    uv = uv.reshape(-1, 2)
    inside = (uv[:, 0] > 0) & (uv[:, 0] < 320) & (uv[:, 1] > 0) & (uv[:, 1] < 240)
    seen, pts = xyz[ahead][inside], uv[inside].astype(np.float32)
    desc = rng.integers(0, 256, (len(seen), 128)).astype(np.uint8)
    own = {**CAMERA, "distortion": dist.tolist()}
    smap = StructureMap.from_lists(seen, desc, [np.arange(len(seen))], [1.25], camera=own)
    back = StructureMap.load(smap.save(tmp_path / "structure.npz"))
    assert back.camera == own                                           # the file keeps the camera
    fix = StructureLocalizer(back, CAMERA).solve(pts, desc, [0])        # CAMERA: the map's, a pinhole
    assert fix is not None and math.hypot(fix.east_m - c[0], fix.north_m - c[1]) < 0.05
    assert fix.rms_px < 0.1
    pinhole = StructureLocalizer(StructureMap.from_lists(seen, desc, [np.arange(len(seen))], [1.25]), CAMERA)
    wrong = pinhole.solve(pts, desc, [0])
    assert wrong is None or wrong.rms_px > 0.3          # residuals a pinhole cannot explain (exact pixels)


def test_the_map_file_round_trips(tmp_path):
    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(30, 3))
    desc = rng.integers(0, 256, (30, 128)).astype(np.uint8)
    m = StructureMap.from_lists(xyz, desc, [np.array([0, 1, 2]), np.array([], np.int32), np.array([2, 5])],
                                [1.2, np.nan, 1.3])
    back = StructureMap.load(m.save(tmp_path / "structure.npz"))
    assert np.allclose(back.xyz, xyz, atol=1e-5) and (back.descriptors == desc).all()
    assert list(back.points_of([0, 2])) == [0, 1, 2, 5] and len(back.points_of([1])) == 0
    assert np.isnan(back.keyframe_up_m[1])


def test_sift_descriptors_follow_colmaps_convention():
    """L1-root normalised, times 512: unit length as floats / 512."""
    rng = np.random.default_rng(0)
    img = (rng.random((240, 320)) * 255).astype(np.uint8)
    img = np.kron(img[::8, ::8], np.ones((8, 8), np.uint8))
    pts, desc, scale, angle = SiftFeatures(500).detect(img)
    assert len(desc) > 50 and desc.dtype == np.uint8 and pts.shape == (len(desc), 2)
    norms = np.linalg.norm(desc.astype(float) / 512.0, axis=1)
    assert np.all(np.abs(norms - 1.0) < 0.05)


def test_a_model_is_placed_by_its_cameras_axes_and_geotags():
    """A model in its own frame (turned, tilted, scaled, shifted) comes back onto the geotags:
    its rotation from the cameras' axes and the compass, its scale and shift from the centres;
    a straight drive (whose roll about the street the centres cannot tell) included."""
    from edge_tools.mapping.sfm import Keyframe, align_to_geotags

    rng = np.random.default_rng(5)
    for path in ("straight", "corner"):
        s = np.arange(40.0)
        if path == "straight":
            e, n, h = s * math.sin(math.radians(70)), s * math.cos(math.radians(70)), np.full(40, 70.0)
        else:
            e = np.where(s < 20, 0.0, s - 20)
            n = np.where(s < 20, s, 20.0)
            h = np.where(s < 20, 0.0, 90.0)
        world = np.column_stack([e, n, np.full(40, 1.25)])
        r_world = np.array([cam_from_world(x) for x in h])           # cam_from_world in the map's frame
        # the model's frame: world = 2.5 * Q @ model + t
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        if np.linalg.det(q) < 0:
            q[:, 0] *= -1
        scale, t = 2.5, np.array([30.0, -12.0, 4.0])
        model = ((world - t) / scale) @ q                               # q^T (world - t) / scale
        r_model = np.array([r @ q for r in r_world])                   # cam_from_model
        kfs = [Keyframe(f"k{i}", np.zeros((2, 2), np.uint8), float(a), float(b), 1.25, float(c), 1.0)
               for i, (a, b, c) in enumerate(zip(e + rng.normal(0, 0.5, 40), n + rng.normal(0, 0.5, 40), h))]
        fit = align_to_geotags(r_model, model, kfs)
        placed = fit.apply(model)
        assert np.median(np.hypot(*(placed[:, :2] - world[:, :2]).T)) < 0.5, path
        assert fit.scale == pytest.approx(scale, rel=0.05)
        assert all(abs((fit.heading_deg(r) - x + 180) % 360 - 180) < 0.5 for r, x in zip(r_model, h))


def test_a_model_that_bends_at_a_turn_is_placed_by_its_straight_part_and_its_tail_left_out():
    """COLMAP's model of a street can curl where the drive turned: its tail's cameras 20 degrees
    off the compass. Fitted whole, the straight part would be rotated a few degrees (every point
    of it metres off at its far end); the placement fits the agreeing majority and drops the tail."""
    from edge_tools.mapping.sfm import Keyframe, _place_straight_part, align_to_geotags, heading_residuals_deg

    rng = np.random.default_rng(8)
    s = np.arange(40.0)
    h = np.where(s < 32, 90.0, 120.0)                               # a turn for the last 8
    e, n = s, np.where(s < 32, 0.0, -(s - 31) * 0.6)
    world = np.column_stack([e, n, np.full(40, 1.25)])
    r_world = [cam_from_world(x) for x in h]
    bend = [cam_from_world(x - 20.0 if i >= 32 else x) for i, x in enumerate(h)]   # the model curls
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    model = (world / 1.7) @ q
    r_model = np.array([r @ q for r in bend])
    kfs = [Keyframe(f"k{i}", np.zeros((2, 2), np.uint8), float(a), float(b), 1.25, float(c), 1.0)
           for i, (a, b, c) in enumerate(zip(e, n, h))]
    whole = align_to_geotags(r_model, model, kfs)
    assert np.median(np.abs(heading_residuals_deg(whole, r_model, kfs)[:32])) > 2.0   # the bend rotates the rest
    fit, keep, limit = _place_straight_part(r_model, model, kfs)
    assert keep[:32].all() and not keep[32:].any() and limit == pytest.approx(3.0)
    assert np.max(np.abs(heading_residuals_deg(fit, r_model[:32], kfs[:32]))) < 0.1
    # a model that does not bend is left whole
    straight = np.array([r @ q for r in r_world])
    fit, keep, _ = _place_straight_part(straight, model, kfs)
    assert keep.all()


def test_a_models_scale_comes_from_the_ground_its_cameras_ride_over():
    """The geotags' wandering bias makes a short model's scale several per cent off; the ground
    the cameras see, their height below them, does not."""
    from edge_tools.mapping.sfm import scale_from_ground

    rng = np.random.default_rng(3)
    true_scale = 2.7                                              # metres per model unit
    cams = np.column_stack([np.arange(40.0), np.zeros(40), np.full(40, 1.3)])
    ground = np.column_stack([rng.uniform(0, 45, 600), rng.uniform(-3, 3, 600), rng.normal(0.0, 0.03, 600)])
    walls = np.column_stack([rng.uniform(0, 45, 900), np.full(900, 6.0), rng.uniform(0.3, 5.0, 900)])
    pts = np.vstack([ground, walls])
    got = scale_from_ground(cams / true_scale, pts / true_scale, np.full(40, 1.3), true_scale * 1.08)
    assert got == pytest.approx(true_scale, rel=0.01)
    assert scale_from_ground(cams / true_scale, walls / true_scale, np.full(40, 1.3), true_scale) is None


def test_colmap_is_given_the_cameras_distortion():
    """A camera that states no distortion is COLMAP's PINHOLE (as every map before); a calibrated
    distortion (OpenCV's k1, k2, p1, p2, k3) is its FULL_OPENCV with the rational terms zero:
    before, the structure from motion took every camera as a pinhole."""
    from edge_tools.mapping.sfm import colmap_camera

    assert colmap_camera(CAMERA) == ("PINHOLE", "228.500000,228.500000,160.000000,120.000000")
    assert colmap_camera({**CAMERA, "distortion": [0.0] * 5})[0] == "PINHOLE"
    model, params = colmap_camera({**CAMERA, "distortion": [-0.2, 0.05, 0.001, -0.002, 0.01]})
    assert model == "FULL_OPENCV"
    assert [float(v) for v in params.split(",")] == [228.5, 228.5, 160.0, 120.0, -0.2, 0.05, 0.001, -0.002, 0.01,
                                                     0.0, 0.0, 0.0]


class _Model:
    """What refined_camera reads of a pycolmap reconstruction: its registered images and its camera."""

    def __init__(self, images: int, params):
        self._n = images
        self.cameras = {1: type("Camera", (), {"params": list(params)})()}

    def num_reg_images(self) -> int:
        return self._n


def test_the_refined_camera_is_the_largest_models_within_what_a_survey_fixes():
    from edge_tools.mapping.sfm import _same_camera, refined_camera

    given = {**CAMERA, "fx": 200.0, "fy": 200.0}
    big, small = _Model(13, [160.0, 160.0, 120.0, -0.1, 0.02]), _Model(4, [120.0, 160.0, 120.0, 0.3, 0.0])
    cam, note = refined_camera({0: small, 1: big}, given)
    assert note["refined"] and cam["fx"] == cam["fy"] == 160.0 and cam["distortion"] == [-0.1, 0.02, 0.0, 0.0, 0.0]
    assert (cam["cx"], cam["cy"], cam["width"]) == (160.0, 120.0, 320)
    assert _same_camera(big, cam) and not _same_camera(small, cam)
    assert _same_camera(_Model(12, [163.0, 160.0, 120.0, -0.09, 0.01]), cam)      # 2 %, 0.01: the same camera
    # refused, and said why: too few keyframes, a focal length the survey cannot have fixed, a radial term past 1
    for models in ({0: _Model(9, [160.0, 160.0, 120.0, 0.0, 0.0])}, {0: _Model(13, [90.0, 160.0, 120.0, 0.0, 0.0])},
                   {0: _Model(13, [160.0, 160.0, 120.0, -1.5, 0.0])}, {}):
        cam, note = refined_camera(models, given)
        assert cam is None and not note["refined"] and "the given camera is kept" in note["note"]


def test_the_height_of_the_inliers_keyframes_is_their_weighted_median():
    rng = np.random.default_rng(2)
    xyz = rng.normal(size=(40, 3))
    desc = rng.integers(0, 256, (40, 128)).astype(np.uint8)
    groups = [np.arange(0, 10), np.arange(10, 40), np.arange(0, 40), np.arange(30, 40)]
    loc = StructureLocalizer(StructureMap.from_lists(xyz, desc, groups, [1.0, 2.0, np.nan, 5.0]), CAMERA)
    assert loc.height_near(np.arange(10, 40), [0, 1, 2, 3]) == 2.0        # keyframe 1 sees 30, keyframe 3 ten
    assert loc.height_near(np.arange(0, 10), [0, 1, 3]) == 1.0            # only keyframe 0 sees them
    assert loc.height_near(np.arange(30, 40), [1, 3]) == pytest.approx(3.5)   # ten each: between the two
    assert loc.height_near(np.arange(0, 10), [1, 3]) == pytest.approx(3.5)    # none sees them: the median
    assert loc.height_near(np.arange(40), [2]) is None                    # no height among the candidates


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.sampled_from([0.5, 1.0, 2.0, 3.0, float("nan")])), min_size=1,
                max_size=6))
def test_height_near_is_the_median_of_each_height_repeated_by_the_inliers_it_sees(keyframes):
    """Each keyframe's height counted once per inlier it sees, the plain median of them (every
    candidate's median where none sees one; None where none has a height)."""
    counts, up = [5 * c for c, _ in keyframes], np.array([h for _, h in keyframes])
    starts = np.concatenate([[0], np.cumsum(counts)]).astype(int)
    groups = [np.arange(a, b) for a, b in zip(starts[:-1], starts[1:])]
    n = max(int(starts[-1]), 1)
    rng = np.random.default_rng(0)
    loc = StructureLocalizer(StructureMap.from_lists(rng.normal(size=(n, 3)), rng.integers(0, 256, (n, 128)).astype(
        np.uint8), groups, up), CAMERA)
    got = loc.height_near(np.arange(starts[-1]), np.arange(len(up)))
    has = np.isfinite(up)
    repeated = np.repeat(up[has], np.array(counts)[has])
    want = None if not has.any() else float(np.median(repeated if len(repeated) else up[has]))
    assert (got is None) == (want is None) and (got is None or got == pytest.approx(want))
