"""The map's report: a picture of the map (keyframes, landmarks and footprint in the map's ENU
plane, with the structure's 3D points and reconstructed keyframe centres where the map holds
them), points per keyframe, the survey GPS about its smoothed track (georegistration residuals)
and the landmarks' reprojection residuals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def reprojection_text(value: float | None) -> str:
    """A structure's mean reprojection error for a person: '0.59 px', or 'none' where no model was kept."""
    return "none" if value is None or value != value else f"{value:.2f} px"


JSON_NAME, PNG_NAME = "report.json", "report.png"


def report_json(result: dict) -> dict:
    return {k: v for k, v in result.items() if k not in ("trajectories", "surveys", "rays", "landmark_rows")}


def write_report(result: dict, out_dir) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    out_dir = Path(out_dir)
    rep = report_json(result)
    (out_dir / JSON_NAME).write_text(json.dumps(rep, indent=1, default=float) + "\n")
    kf = np.load(out_dir / "keyframes.npz")
    poses, points = kf["poses"], kf["points"]
    fp = json.loads((out_dir / "footprint.json").read_text())
    fig = plt.figure(figsize=(14, 8))
    ax = fig.add_subplot(1, 2, 1)
    for e, n in poses[:, :2]:
        ax.add_patch(Circle((e, n), fp["radius_m"], color="tab:blue", alpha=0.03, lw=0))
    for s, tr in zip(result["surveys"], result["trajectories"], strict=True):
        ax.plot(s.gps_en[tr.inlier, 0], s.gps_en[tr.inlier, 1], ".", ms=2, color="tab:red", alpha=0.5)
        ax.plot(s.gps_en[~tr.inlier, 0], s.gps_en[~tr.inlier, 1], "x", ms=5, color="k")
        ax.plot(tr.en[:, 0], tr.en[:, 1], "-", lw=0.8, color="tab:orange")
    ax.quiver(poses[:, 0], poses[:, 1], np.sin(np.radians(poses[:, 2])), np.cos(np.radians(poses[:, 2])),
              scale=40, width=0.002, color="tab:blue")
    sfm = rep.get("structure")
    if (out_dir / "structure.npz").is_file():
        with np.load(out_dir / "structure.npz") as z:
            xyz = z["xyz"]
        ax.plot(xyz[:, 0], xyz[:, 1], ",", color="0.4", alpha=0.5, zorder=0)
        if "centres" in kf.files:
            c = kf["centres"]
            ax.plot(c[:, 0], c[:, 1], ".", ms=2, color="tab:purple")
    for lm in result["landmark_rows"]:
        ax.plot(lm["east_m"], lm["north_m"], "^" if lm["facing_deg"] is not None else "s", color="tab:green", ms=7)
        ax.annotate(lm["cls"], (lm["east_m"], lm["north_m"]), fontsize=6, xytext=(3, 3), textcoords="offset points")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    title = (f"{len(poses)} keyframes (arrows), {len(result['landmark_rows'])} landmarks (green), GPS (red; "
             f"x refused), footprint {rep['footprint_area_m2']:.0f} m^2 (blue)")
    if sfm:
        c2g = sfm["centre_to_geotag_m"]
        title += (f"\nstructure: {sfm['points']} 3D points (grey), {sfm['keyframes_registered']} keyframes reconstructed "
                  f"in {sfm['models']} model(s) (purple), {c2g['mean'] or 0:.2f} m from their geotags (mean), "
                  f"reprojection {reprojection_text(sfm['reprojection_error_px'])}")
    ax.set_title(title, fontsize=8)
    a2 = fig.add_subplot(3, 2, 2)
    a2.hist(points, bins=30, color="tab:blue", alpha=0.7, label="ORB (place database)")
    title2 = f"points per keyframe: ORB mean {np.mean(points):.0f}"
    if (out_dir / "structure.npz").is_file():
        with np.load(out_dir / "structure.npz") as z:
            per = np.diff(z["starts"])
        a2.hist(per, bins=30, color="tab:purple", alpha=0.7, label="3D points seen (structure)")
        title2 += f", 3D points seen mean {np.mean(per):.0f}"
        a2.legend(fontsize=7)
    a2.set_xlabel("points per keyframe")
    a2.set_title(title2, fontsize=9)
    a3 = fig.add_subplot(3, 2, 4)
    for s, tr in zip(result["surveys"], result["trajectories"], strict=True):
        a3.plot(s.gps_t, tr.residual_m, ".", ms=3)
    g = rep["georegistration_residual_m"]
    a3.set_xlabel("time (s)")
    a3.set_ylabel("m")
    a3.set_title(f"survey GPS about the smoothed track: mean {g['mean']:.2f} m, p95 {g['p95']:.2f} m", fontsize=9)
    a4 = fig.add_subplot(3, 2, 6)
    lm = rep["landmarks"]
    a4.bar(range(len(result["landmark_rows"])), [r["rays"] for r in result["landmark_rows"]], color="tab:green")
    a4.set_xlabel("landmark")
    a4.set_ylabel("rays")
    rp = lm["reprojection_px"]
    a4.set_title(f"{lm['landmarks']} landmarks from {lm['rays_used']} of {lm['rays']} detections; reprojection "
                 f"mean {rp['mean'] or 0:.1f} px, p95 {rp['p95'] or 0:.1f} px", fontsize=9)
    fig.tight_layout()
    png = out_dir / PNG_NAME
    fig.savefig(png, dpi=100)
    plt.close(fig)
    return [out_dir / JSON_NAME, png]
