"""``edge map build`` / ``edge map info`` / ``--map``: a short simulated survey drive to a map
folder (keyframes geotagged by its GPS and compass, place database, triangulated landmarks,
footprint, report), checked like the models, and a replay against it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from edge.geodesy import Datum, geodetic_to_local, local_to_geodetic
from edge.localization.structure import StructureMap
from edge.loop.playback import session_start_ns
from edge.map.folder import MapError, MapFolder
from edge.session.channels import truth
from edge.session.reader import SessionReader
from edge_cli.main import main
from tests.cli_runner import run_cli
from sim.session import generate_session

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.timeout(900)         # renders, builds and replays: minutes on a loaded 2-core machine


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    work = tmp_path_factory.mktemp("map")
    session = work / "survey.mcap"
    generate_session(session, "clear", 30.0, seed=16, progress=None)
    rc, out = run_cli(["map", "build", str(session), "--out", str(work / "street"), "--models", str(ROOT / "models"),
                    "--json"])
    assert rc == 0
    return json.loads(out), work, session


def test_the_map_is_a_checked_folder_with_a_report(survey):
    report, work, _ = survey
    m = MapFolder.load(work / "street")
    assert set(m.manifest["files"]) >= {"place_db", "landmarks", "footprint", "keyframes"}
    # structure from motion ran (COLMAP) and says what it kept: a model placed on the geotags is
    # kept only if it lies on them, else refused and counted; the map holds structure iff one was kept
    sfm = report["structure"]
    assert sfm["engine"].startswith("COLMAP") and sfm["models"] >= 1
    assert ("structure" in m.manifest["files"]) == (sfm["points"] > 0) == (sfm["models_refused"] < sfm["models"])
    for line in sfm["log"]:
        off, limit = (float(line.split(key)[1].split(" m")[0]) for key in ("centres ", "limit "))
        n = int(line.split(": ")[1].split(" keyframes")[0])
        bend = int(line.split("; ")[2].split(" keyframes")[0]) if "left out (a bend)" in line else 0
        assert (off > limit or n - bend < 10) == ("refused" in line)
    ties = sfm["ties"]                      # the models tied to each other: how far each moved, what it keeps
    assert (ties["links"] == 0) == (ties["models_tied"] == 0) and ties["models_tied"] <= sfm["models"]
    assert ties["shift_m"]["max"] >= ties["shift_m"]["median"] >= 0.0
    if sfm["points"]:
        assert 0.0 < ties["placement_sigma_m"]["median"] <= ties["placement_sigma_m"]["p95"]
        # which model placed each keyframe: every placed keyframe names one, the others none
        smap = StructureMap.load(work / "street" / "structure.npz")
        assert np.array_equal(smap.keyframe_model >= 0, np.isfinite(smap.keyframe_sigma_m))
        assert len(set(smap.keyframe_model[smap.keyframe_model >= 0].tolist())) == sfm["models"] - sfm["models_refused"]
    assert report["keyframes"] >= 20 and report["gps_fixes"] >= 25
    assert m.manifest["built"]["sessions"] and m.manifest["built"]["commit"]
    assert (work / "street" / "report.png").stat().st_size > 20_000
    assert json.loads((work / "street" / "report.json").read_text())["keyframes"] == report["keyframes"]
    rc, out = run_cli(["map", "info", str(work / "street"), "--json"])
    info = json.loads(out)
    assert rc == 0 and info["footprint"]["keyframes"] == report["keyframes"]


def test_the_keyframes_are_geotagged_near_the_truth_and_the_footprint_covers_the_drive(survey):
    _, work, session = survey
    m = MapFolder.load(work / "street")
    reader = SessionReader(session)
    tr = truth(reader)
    lat, lon = local_to_geodetic(tr["east_m"], tr["north_m"], Datum(**reader.metadata["datum"]))
    e, n = geodetic_to_local(lat, lon, m.datum)
    assert all(m.footprint.contains(a, b) for a, b in zip(e[30:-30], n[30:-30]))
    kf = np.load(work / "street" / "keyframes.npz")
    t_true = (tr["t_ns"] - session_start_ns(reader)) / 1e9
    t_kf = np.array([float(name.split("-")[1]) for name in kf["names"]])
    err = np.hypot(kf["poses"][:, 0] - np.interp(t_kf, t_true, e), kf["poses"][:, 1] - np.interp(t_kf, t_true, n))
    assert np.median(err) < 8.0          # the survey GPS's error, smoothed: a consumer receiver's bias stays
    # the kept reconstruction (placed on the geotags and the compass) is about as true as they are
    ok = ~np.isnan(kf["centres"][:, 0])
    if ok.any():
        rec = np.hypot(kf["centres"][ok, 0] - np.interp(t_kf[ok], t_true, e),
                       kf["centres"][ok, 1] - np.interp(t_kf[ok], t_true, n))
        assert np.median(rec) < np.median(err) + 2.0


def test_a_tampered_or_missing_map_is_a_one_line_error(survey, tmp_path, capsys):
    import shutil

    _, work, session = survey
    bad = tmp_path / "bad"
    shutil.copytree(work / "street", bad)
    (bad / "landmarks.json").write_text((bad / "landmarks.json").read_text() + " ")
    with pytest.raises(MapError, match="sha256"):
        MapFolder.load(bad)
    assert main(["replay", str(session), "--map", str(bad), "--quiet"]) == 2
    assert "sha256" in capsys.readouterr().err
    assert main(["map", "info", str(tmp_path)]) == 2
    assert "not a map" in capsys.readouterr().err
    assert main(["map", "build", str(session), "--out", str(work / "street")]) == 2      # not over a map
    assert "not empty" in capsys.readouterr().err
    # a calibration (it states a distortion) is not refined from a survey
    from edge.intrinsics import CameraIntrinsics
    CameraIntrinsics(320, 240, 228.5, 228.5, 160.0, 120.0, (-0.1, 0.01, 0.0, 0.0, 0.0)).save(tmp_path / "cal.json")
    assert main(["map", "build", str(session), "--out", str(tmp_path / "refined"), "--intrinsics",
                 str(tmp_path / "cal.json"), "--refine-intrinsics", "--models", str(ROOT / "models")]) == 2
    err = capsys.readouterr().err
    assert "never calibrated" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    # nominal intrinsics (no calibration's rms_px) are built with, and the build says how to refine them
    CameraIntrinsics(320, 240, 200.0, 200.0, 160.0, 120.0).save(tmp_path / "nominal.json")
    assert main(["map", "build", str(session), "--out", str(tmp_path / "nominal"), "--intrinsics",
                 str(tmp_path / "nominal.json"), "--no-structure", "--models", str(ROOT / "models")]) == 0
    assert "--refine-intrinsics" in capsys.readouterr().err
    assert json.loads((tmp_path / "nominal" / "report.json").read_text())["intrinsics"] == \
        {"calibrated": False, "refine_asked": False}


def test_a_replay_against_the_map_localizes_in_it(survey):
    _, work, session = survey
    rc, out = run_cli(["replay", str(session), "--map", str(work / "street"), "--models", str(ROOT / "models"),
                    "--json", "--quiet"])
    rep = json.loads(out)
    assert rc == 0 and rep["map"]["name"] == "street" and rep["reference"] == "truth"
    assert rep["map"]["refused_off_map"] == 0
    assert rep["vision_fused"]["wrong_place"] == 0
    # by default, a map that holds structure is localized in by its 3D points alone (vision.on_map);
    # one without, by the place match and its landmarks. Either way the map is the survey GPS's,
    # bias and all: vision in it is about as good as that GPS was
    if "structure" in MapFolder.load(work / "street").manifest["files"]:
        assert rep["fused_vision_method"] == "structure" and set(rep["vision"]) == {"structure"}
        assert rep["vision"]["structure"]["position_error_m"]["n"] > 10
        assert rep["counts"]["filter"]["map_offset_starts"] >= 1      # its fixes share their model's offset
        assert rep["vision"]["structure"]["position_error_m"]["mean"] < 8.0
    else:
        assert rep["fused_vision_method"] == "landmarks"
        assert rep["vision"]["place"]["position_error_m"]["n"] > 10
        assert rep["vision"]["place"]["position_error_m"]["mean"] < 8.0
    # methods asked for by name hold on a map too: the place match is run and reported beside them
    rc, out = run_cli(["replay", str(session), "--map", str(work / "street"), "--models", str(ROOT / "models"),
                       "--json", "--quiet", "--methods", "edge_cnn,place,landmarks"])
    rep = json.loads(out)
    assert rc == 0 and rep["fused_vision_method"] == "landmarks"
    assert "edge_cnn" in rep["map"]["models_left_out"]           # trained on the models' own street
    assert rep["vision"]["place"]["position_error_m"]["n"] > 10
    assert rep["vision"]["place"]["position_error_m"]["mean"] < 8.0
    # structure fused where asked: its PnP pose where the map holds structure, else said and landmarks
    rc, out = run_cli(["replay", str(session), "--map", str(work / "street"), "--models", str(ROOT / "models"),
                       "--json", "--quiet", "--methods", "structure,place,landmarks", "--fuse", "structure,landmarks"])
    rep = json.loads(out)
    assert rc == 0 and rep["fused_vision_method"] == "structure > landmarks"
    if "structure" in MapFolder.load(work / "street").manifest["files"]:
        assert rep["map"]["structure"] == "used"
        if "structure" in rep["vision"]:
            assert rep["vision"]["structure"]["position_error_m"]["mean"] < 8.0
    else:
        assert rep["map"]["structure"].startswith("left out") and "structure" not in rep["vision"]


def test_one_thread_builds_the_same_map_bit_for_bit(survey, tmp_path):
    """COLMAP's threads make two builds of one survey differ; with --threads 1 (and the same seed)
    every file of the map is the same."""
    _, work, session = survey
    sums = []
    for k in range(2):
        rc, _ = run_cli(["map", "build", str(session), "--out", str(tmp_path / f"m{k}"), "--models",
                         str(ROOT / "models"), "--threads", "1", "--json"])
        assert rc == 0
        sums.append({f: e["sha256"] for f, e in MapFolder.load(tmp_path / f"m{k}").manifest["files"].items()})
    assert sums[0] == sums[1]
