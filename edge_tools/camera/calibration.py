"""Camera calibration from photos or a video of a chessboard (or a ChArUco board), with OpenCV.

Corners are found with ``findChessboardCorners`` and refined to sub-pixel accuracy (a ChArUco
board: ``CharucoDetector``, which also accepts a partly seen board); ``calibrateCamera`` fits the
pinhole matrix and five distortion coefficients. Views whose reprojection RMS is more than three
times the median and over half a pixel (a board found wrongly, motion blur) are dropped and the fit is repeated; they
are reported, never silently lost. Units: pixels of the images given; ``square_mm`` only scales
the board (the intrinsics do not depend on it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from edge.intrinsics import CameraIntrinsics

VIDEO_SUFFIXES = {".mp4", ".mov", ".avi", ".mkv", ".m4v", ".webm"}
MAX_VIDEO_VIEWS = 40
OUTLIER_FACTOR = 3.0
OUTLIER_FLOOR_PX = 0.5         # a view within this RMS is never an outlier
MIN_VIEWS = 3


@dataclass
class View:
    name: str
    image_points: np.ndarray      # (n, 2) px
    object_points: np.ndarray     # (n, 3) board mm
    residuals: np.ndarray | None = None   # (n, 2) px after the fit
    rms_px: float | None = None


@dataclass
class Calibration:
    intrinsics: CameraIntrinsics
    rms_px: float
    views: list[View]
    dropped: list[View] = field(default_factory=list)     # outliers after the first fit
    no_board: list[str] = field(default_factory=list)     # images or frames without a board
    unreadable: list[str] = field(default_factory=list)

    def summary(self) -> dict:
        i = self.intrinsics
        return {"fx": i.fx, "fy": i.fy, "cx": i.cx, "cy": i.cy, "width": i.width, "height": i.height,
                "distortion": list(i.distortion), "rms_px": self.rms_px, "hfov_deg": i.hfov_deg,
                "views_used": len(self.views), "views_dropped": [v.name for v in self.dropped],
                "no_board": self.no_board, "unreadable": self.unreadable,
                "per_view_rms_px": {v.name: v.rms_px for v in self.views},
                "pipeline_320x240": {k: getattr(i.for_pipeline(), k) for k in ("fx", "fy", "cx", "cy")}}


def parse_board(text: str) -> tuple[int, int]:
    """``COLSxROWS`` inner corners (chessboard) or squares (ChArUco), e.g. ``9x6``."""
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--board {text!r}: expected COLSxROWS, e.g. 9x6") from None
    if cols < 2 or rows < 2:
        raise ValueError(f"--board {text!r}: at least 2x2")
    return cols, rows


def frames_of(inputs) -> list[tuple[str, np.ndarray | None]]:
    """(name, grey image or None where unreadable) of image files, folders of them, and videos
    (up to ``MAX_VIDEO_VIEWS`` frames spread evenly over each)."""
    out = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            files = sorted(f for f in p.iterdir() if f.suffix.lower() in {".jpg", ".jpeg", ".png", ".bmp", ".tif",
                                                                           ".tiff"})
            if not files:
                raise ValueError(f"{p}: no images in the folder")
            out += [(str(f), cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)) for f in files]
        elif p.suffix.lower() in VIDEO_SUFFIXES:
            cap = cv2.VideoCapture(str(p))
            n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
            if not cap.isOpened() or n <= 0:
                raise ValueError(f"{p}: not a readable video")
            for k in np.unique(np.linspace(0, n - 1, min(n, MAX_VIDEO_VIEWS)).astype(int)):
                cap.set(cv2.CAP_PROP_POS_FRAMES, int(k))
                ok, frame = cap.read()
                out.append((f"{p}#{k}", cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if ok else None))
            cap.release()
        elif p.is_file():
            out.append((str(p), cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)))
        else:
            raise ValueError(f"{p}: no such file or folder")
    return out


def chessboard_views(frames, board: tuple[int, int], square_mm: float):
    cols, rows = board
    grid = np.zeros((cols * rows, 3), np.float32)
    grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_mm
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-3)
    views, missing = [], []
    for name, img in frames:
        found, corners = cv2.findChessboardCorners(img, (cols, rows), cv2.CALIB_CB_ADAPTIVE_THRESH +
                                                   cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not found:
            missing.append(name)
            continue
        corners = cv2.cornerSubPix(img, corners, (11, 11), (-1, -1), criteria)
        views.append(View(name, corners.reshape(-1, 2).astype(np.float64), grid.astype(np.float64)))
    return views, missing


def charuco_board(board: tuple[int, int], square_mm: float, marker_mm: float, dictionary: str):
    try:
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    except AttributeError:
        raise ValueError(f"--dictionary {dictionary!r}: not an OpenCV ArUco dictionary (e.g. DICT_5X5_100)") from None
    if not 0 < marker_mm < square_mm:
        raise ValueError(f"--marker-mm {marker_mm} must lie between 0 and --square-mm {square_mm}")
    return cv2.aruco.CharucoBoard(board, square_mm, marker_mm, d)


def charuco_views(frames, cboard, min_corners: int = 6):
    detector = cv2.aruco.CharucoDetector(cboard)
    all_obj = cboard.getChessboardCorners()
    views, missing = [], []
    for name, img in frames:
        corners, ids, _, _ = detector.detectBoard(img)
        if corners is None or ids is None or len(ids) < min_corners:
            missing.append(name)
            continue
        views.append(View(name, corners.reshape(-1, 2).astype(np.float64),
                          np.asarray(all_obj, np.float64)[ids.ravel()]))
    return views, missing


def _fit(views, size):
    obj = [v.object_points.astype(np.float32) for v in views]
    img = [v.image_points.astype(np.float32) for v in views]
    rms, k, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, size, None, None)
    for v, r, t in zip(views, rvecs, tvecs, strict=True):
        proj, _ = cv2.projectPoints(v.object_points, r, t, k, dist)
        v.residuals = proj.reshape(-1, 2) - v.image_points
        v.rms_px = float(np.sqrt(np.mean(np.sum(v.residuals ** 2, axis=1))))
    return float(rms), k, dist.ravel()


def calibrate(inputs, board: tuple[int, int], square_mm: float = 25.0, charuco: tuple[float, str] | None = None,
              progress=None) -> Calibration:
    """``charuco``: (marker side mm, dictionary name) for a ChArUco board of ``board`` squares."""
    if not (math.isfinite(square_mm) and square_mm > 0):
        raise ValueError(f"--square-mm {square_mm}: a positive length")
    frames = frames_of(inputs)
    unreadable = [n for n, img in frames if img is None]
    frames = [(n, img) for n, img in frames if img is not None]
    if not frames:
        raise ValueError("no readable image among the inputs")
    sizes = {img.shape[::-1] for _, img in frames}
    if len(sizes) > 1:
        raise ValueError(f"the images have several sizes {sorted(sizes)}: calibrate one camera mode at a time")
    size = sizes.pop()
    if progress:
        progress(f"finding the board in {len(frames)} images ({size[0]}x{size[1]})...")
    if charuco:
        views, missing = charuco_views(frames, charuco_board(board, square_mm, charuco[0], charuco[1]))
    else:
        views, missing = chessboard_views(frames, board, square_mm)
    if len(views) < MIN_VIEWS:
        raise ValueError(f"the board ({board[0]}x{board[1]}) was found in {len(views)} of {len(frames)} images; "
                         f"at least {MIN_VIEWS} are needed (check --board: inner corners for a chessboard)")
    rms, k, dist = _fit(views, size)
    med = float(np.median([v.rms_px for v in views]))
    dropped = [v for v in views if v.rms_px > max(OUTLIER_FACTOR * med, OUTLIER_FLOOR_PX)]
    if dropped and len(views) - len(dropped) >= MIN_VIEWS:
        views = [v for v in views if v not in dropped]
        rms, k, dist = _fit(views, size)
    else:
        dropped = []
    intr = CameraIntrinsics(size[0], size[1], float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]),
                            tuple(float(d) for d in dist[:5]),
                            {"rms_px": round(rms, 4), "views": len(views),
                             "board": f"{board[0]}x{board[1]} {'charuco' if charuco else 'chessboard'}",
                             "square_mm": square_mm, "source": "edge calibrate camera"})
    return Calibration(intr, rms, views, dropped, missing, unreadable)


def plot_calibration(cal: Calibration, path) -> Path:
    """Residuals (every corner's reprojection error vector), per-view RMS, and where in the
    image the corners fell (coverage: a calibration is only good where it saw the board)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(15, 4.6))
    res = np.concatenate([v.residuals for v in cal.views])
    a1.scatter(res[:, 0], res[:, 1], s=3, alpha=0.4)
    lim = max(float(np.abs(res).max()) * 1.1, 0.1)
    a1.set_xlim(-lim, lim)
    a1.set_ylim(-lim, lim)
    a1.set_aspect("equal")
    a1.set_xlabel("residual x (px)")
    a1.set_ylabel("residual y (px)")
    a1.set_title(f"reprojection residuals, RMS {cal.rms_px:.3f} px")
    names = [Path(v.name).name for v in cal.views]
    a2.bar(range(len(names)), [v.rms_px for v in cal.views])
    a2.set_xticks(range(len(names)), names, rotation=90, fontsize=6)
    a2.set_ylabel("RMS (px)")
    a2.set_title(f"per view ({len(cal.views)} used, {len(cal.dropped)} dropped, {len(cal.no_board)} without a board)")
    i = cal.intrinsics
    for v in cal.views:
        a3.plot(v.image_points[:, 0], v.image_points[:, 1], ".", ms=2)
    a3.set_xlim(0, i.width)
    a3.set_ylim(i.height, 0)
    a3.set_aspect("equal")
    a3.set_title(f"coverage: corners in the {i.width}x{i.height} image")
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
