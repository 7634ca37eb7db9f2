"""``edge calibrate camera``: OpenCV's calibration on boards rendered through a known camera
(the truth is known), on real photos, and the intrinsics of the pipeline's 320x240 frames."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from conftest import skip_or_fail

from edge.frames import to_320x240
from edge.intrinsics import CameraIntrinsics
from edge_cli.main import main
from edge_tools.camera.calibration import calibrate, parse_board

TRUE = CameraIntrinsics(640, 480, 520.0, 518.0, 322.0, 236.0)


def _pose(k: int):
    rng = np.random.default_rng(k)
    rvec = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)])
    tvec = np.array([rng.uniform(-60, -20), rng.uniform(-50, -10), rng.uniform(280, 420)])
    return rvec, tvec


def _render(board_img: np.ndarray, px_per_mm: float, rvec, tvec, size=(640, 480)) -> np.ndarray:
    """The board picture seen through TRUE at a pose: its plane's homography K [r1 r2 t]."""
    r, _ = cv2.Rodrigues(rvec)
    h = TRUE.matrix @ np.column_stack([r[:, 0], r[:, 1], tvec])
    s = np.diag([1.0 / px_per_mm, 1.0 / px_per_mm, 1.0])        # board pixels -> mm
    return cv2.warpPerspective(board_img, h @ s, size, borderValue=255)


def chessboard_photos(tmp_path, views=12, cols=9, rows=6, square_px=40, square_mm=20.0):
    sq = np.zeros(((rows + 1) * square_px, (cols + 1) * square_px), np.uint8)
    for i in range(rows + 1):
        for j in range(cols + 1):
            if (i + j) % 2 == 0:
                sq[i * square_px:(i + 1) * square_px, j * square_px:(j + 1) * square_px] = 255
    img = cv2.copyMakeBorder(sq, square_px, square_px, square_px, square_px, cv2.BORDER_CONSTANT, value=255)
    # the inner corner (0, 0) lies 2 squares from the picture's edge: shift the origin there
    paths = []
    for k in range(views):
        rvec, tvec = _pose(k)
        r, _ = cv2.Rodrigues(rvec)
        tvec = tvec - r @ np.array([2 * square_mm, 2 * square_mm, 0.0])
        p = tmp_path / f"board{k:02d}.png"
        cv2.imwrite(str(p), cv2.GaussianBlur(_render(img, square_px / square_mm, rvec, tvec), (3, 3), 0.6))
        paths.append(p)
    return paths


def test_a_rendered_chessboard_gives_back_the_camera(tmp_path):
    paths = chessboard_photos(tmp_path)
    cal = calibrate(paths, (9, 6), 20.0)
    i = cal.intrinsics
    assert (i.width, i.height) == (640, 480)
    assert i.fx == pytest.approx(TRUE.fx, rel=0.01) and i.fy == pytest.approx(TRUE.fy, rel=0.01)
    assert i.cx == pytest.approx(TRUE.cx, abs=3.0) and i.cy == pytest.approx(TRUE.cy, abs=3.0)
    assert cal.rms_px < 0.3 and len(cal.views) == 12 and not cal.no_board


def test_the_command_writes_the_intrinsics_the_plot_and_json(tmp_path, capsys):
    paths = chessboard_photos(tmp_path, views=8)
    (tmp_path / "blank.png").write_bytes(cv2.imencode(".png", np.full((480, 640), 255, np.uint8))[1].tobytes())
    out = tmp_path / "cam.json"
    rc = main(["calibrate", "camera", *map(str, paths), str(tmp_path / "blank.png"), "--board", "9x6",
               "--square-mm", "20", "--out", str(out), "--json"])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    for key in ("fx", "fy", "cx", "cy", "distortion", "rms_px"):
        assert key in printed
    assert printed["no_board"] == [str(tmp_path / "blank.png")]          # reported, not lost
    assert (tmp_path / "cam.png").stat().st_size > 10_000
    loaded = CameraIntrinsics.load(out)
    assert loaded.fx == pytest.approx(printed["fx"]) and len(loaded.distortion) == 5


def test_bad_boards_and_inputs_are_one_line_errors(tmp_path, capsys):
    paths = chessboard_photos(tmp_path, views=3)
    assert main(["calibrate", "camera", *map(str, paths), "--board", "7x7", "--out", str(tmp_path / "c.json")]) == 2
    assert "found in 0 of 3" in capsys.readouterr().err
    assert main(["calibrate", "camera", str(tmp_path / "none"), "--board", "9x6", "--out", str(tmp_path / "c.json")]) == 2
    with pytest.raises(ValueError):
        parse_board("9by6")


def test_a_rendered_charuco_board_gives_back_the_camera(tmp_path):
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_5X5_100)
    board = cv2.aruco.CharucoBoard((7, 5), 30.0, 21.0, d)
    px_per_mm = 4.0
    img = board.generateImage((int(7 * 30 * px_per_mm), int(5 * 30 * px_per_mm)), marginSize=0)
    paths = []
    for k in range(10):
        rvec, tvec = _pose(100 + k)
        p = tmp_path / f"charuco{k:02d}.png"
        cv2.imwrite(str(p), _render(img, px_per_mm, rvec, tvec * np.array([1.0, 1.0, 1.3])))
        paths.append(p)
    cal = calibrate(paths, (7, 5), 30.0, charuco=(21.0, "DICT_5X5_100"))
    assert cal.intrinsics.fx == pytest.approx(TRUE.fx, rel=0.02) and len(cal.views) >= 8


def test_the_pipeline_intrinsics_follow_the_crop_and_scale():
    """A point projected at the camera's size, then cropped and scaled like every frame, lands
    where the derived intrinsics project it."""
    cam = CameraIntrinsics(848, 480, 600.0, 600.0, 430.0, 245.0)
    pipe = cam.for_pipeline()
    assert (pipe.width, pipe.height) == (320, 240)
    img = np.zeros((480, 848), np.uint8)
    x, y, z = 0.3, -0.12, 2.0
    u, v = cam.fx * x / z + cam.cx, cam.fy * y / z + cam.cy
    cv2.circle(img, (int(round(u)), int(round(v))), 6, 255, -1)
    small = to_320x240(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))[:, :, 0].astype(float)
    ys, xs = np.nonzero(small > 20)
    w = small[ys, xs]
    uc, vc = (xs * w).sum() / w.sum(), (ys * w).sum() / w.sum()
    u2, v2 = pipe.fx * x / z + pipe.cx, pipe.fy * y / z + pipe.cy
    assert math.hypot(uc - u2, vc - v2) < 0.6 + abs(u - round(u)) + abs(v - round(v))


def test_real_photos_calibrate_under_half_a_pixel(shared_data):
    folder = shared_data / "camera-calibration" / "stereo-left"
    if not folder.is_dir():
        skip_or_fail(f"{folder} absent", "SHARED_DATA")
    cal = calibrate([folder], (9, 6))
    i = cal.intrinsics
    assert len(cal.views) == 25 and cal.rms_px < 0.5
    assert i.fx == pytest.approx(i.fy, rel=0.02)
    assert abs(i.cx - i.width / 2) < 0.1 * i.width and abs(i.cy - i.height / 2) < 0.1 * i.height
