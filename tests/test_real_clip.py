"""A real GoPro clip (GPS, magnetometer, video; 9,000 km from the simulated street) through the
loop: against the shipped map nothing of vision is fused and the GPS is never condemned; with
its GPS left out nothing is fused that nothing supports; against a map built from the clip (its
camera never calibrated: refined by the build, its compass 57 degrees off: corrected by the
track), vision agrees with the GPS. Reported against the GPS, since a real drive has no truth."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import skip_or_fail

from edge.intrinsics import CameraIntrinsics
from edge_cli.main import main
from edge.map.folder import MapFolder
from tests.cli_runner import run_cli

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.timeout(900)         # renders, builds and replays: minutes on a loaded 2-core machine


@pytest.fixture(scope="module")
def clip(shared_data, tmp_path_factory):
    mp4 = shared_data / "video" / "gopro-max-heromode.mp4"
    if not mp4.is_file():
        skip_or_fail(f"{mp4} absent", "SHARED_DATA")
    work = tmp_path_factory.mktemp("clip")
    assert main(["import", "gopro", str(mp4), "--out", str(work / "gopro.mcap")]) == 0
    assert main(["import", "gopro", str(mp4), "--no-gps", "--out", str(work / "nogps.mcap")]) == 0
    return work


def test_against_the_shipped_map_vision_sleeps_and_gps_is_trusted(clip):
    rc, out = run_cli(["replay", str(clip / "gopro.mcap"), "--models", str(ROOT / "models"), "--json", "--quiet",
                    "--report", str(clip / "report")])
    rep = json.loads(out)
    assert rc == 0 and rep["reference"] == "gps"
    assert rep["map"]["fused"] == 0 and rep["map"]["initialised_by_vision"] == 0
    assert rep["frames"]["asleep_off_map"] > 0 and rep["frames"]["processed"] == 0
    states = {e["new"] for e in rep["health_events"] if e["sensor"] == "gps"}
    assert not states & {"suspect", "degraded"}
    assert rep["counts"]["loop"]["plane_moved"] == 1          # the loop works where the robot is
    # fused within the GPS's own scatter
    assert rep["fused"]["position_error_m"]["mean"] < rep["gps"]["stated_sigma_m"]["mean"]
    assert (clip / "report" / "replay-map.png").is_file()


def test_without_gps_nothing_unsupported_is_fused(clip):
    rc, out = run_cli(["replay", str(clip / "nogps.mcap"), "--models", str(ROOT / "models"), "--json", "--quiet"])
    rep = json.loads(out)
    assert rc == 0 and rep["reference"] == "none"
    assert rep["map"]["fused"] == 0 and rep["map"]["initialised_by_vision"] == 0


def test_a_map_built_from_the_clip_agrees_with_its_gps(clip):
    """The user's path for a camera never calibrated: nominal intrinsics, refined by the build
    (--refine-intrinsics; one thread, so the same map on every run of this machine). Held at the
    nominal pinhole, this clip's reconstruction bends 40 degrees over 13 m on some seeds, and a
    frame's pose was judged by the height of the whole map's middle: 2 of 22 frames fixed in CI."""
    w = 848
    fx = (w / 2) / math.tan(math.radians(95 / 2))         # nominal: the clip's camera was never calibrated
    CameraIntrinsics(848, 480, fx, fx, 424, 240).for_pipeline().save(clip / "nominal.json")
    rc, out = run_cli(["map", "build", str(clip / "gopro.mcap"), "--out", str(clip / "map"), "--intrinsics",
                       str(clip / "nominal.json"), "--declination", "11.5", "--models", str(ROOT / "models"),
                       "--refine-intrinsics", "--threads", "1", "--json"])
    built = json.loads(out)
    assert rc == 0 and built["keyframes"] >= 5
    assert built["compass_bias_applied"] == [True]          # the clip's compass reads 57 deg off its track
    refinement = built["structure"]["camera_refinement"]
    assert refinement["refined"] and refinement["fx_px"] != pytest.approx(refinement["given_fx_px"], rel=0.01)
    assert "camera" in np.load(clip / "map" / "structure.npz").files   # the points keep the refined camera
    rc, out = run_cli(["replay", str(clip / "gopro.mcap"), "--map", str(clip / "map"), "--models", str(ROOT / "models"),
                    "--json", "--quiet"])
    rep = json.loads(out)
    # the default on a map that holds structure is its 3D points alone (vision.on_map), else the place match
    method = "structure" if "structure" in MapFolder.load(clip / "map").manifest["files"] else "place"
    assert method == "structure"
    processed = rep["frames"]["processed"]
    assert rc == 0 and rep["vision"][method]["position_error_m"]["n"] >= processed // 2 >= 5
    assert rep["vision"][method]["position_error_m"]["mean"] < 3.0
    assert rep["vision_fused"]["wrong_place"] == 0
