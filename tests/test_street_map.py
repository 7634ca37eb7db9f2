"""A map of the street the models were trained on keeps the models that regress that street's
coordinates (the paper's FFNN, CNN, AlexNet and the edge CNN), their estimates turned into the
map's own frame; a map of another place leaves them out (issue 13: the simulated street as a
built map). The maps here are folders made from the models' own street: its place database's
poses as the footprint, in the frame of a datum tens of metres from the street's."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge.geodesy import Datum, geodetic_to_local, local_to_geodetic
from edge.localization.suite import LocalizationSuite, find_suite
from edge.map.folder import write_manifest
from edge.map.footprint import Footprint
from sim.camera import CameraPose
from sim.render import Conditions, Renderer
from sim.world import build_world

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"


def _map_of(tmp: Path, name: str, shift_m: tuple[float, float]) -> tuple[Path, Datum]:
    """A map folder of the models' street, its footprint moved by ``shift_m`` (east, north)."""
    cfg = json.loads(find_suite(MODELS).read_text())
    street = Datum(**cfg["datum"])
    datum = Datum(*local_to_geodetic(-30.0, 5.0, street), street.alt_m)   # the map's own origin
    with np.load(MODELS / cfg["models"]["place"]) as z:
        poses = z["poses"]
    where = np.array([geodetic_to_local(*local_to_geodetic(e, n, street), datum) for e, n in poses[:, :2]])
    out = tmp / name
    out.mkdir()
    shutil.copy(MODELS / cfg["models"]["place"], out / "place-db.npz")
    shutil.copy(MODELS / cfg["landmark_map"], out / "landmarks.json")
    (out / "footprint.json").write_text(json.dumps(Footprint(where + np.array(shift_m), 15.0).to_json()))
    write_manifest(out, name=name, datum=datum, declination_deg=float(cfg["declination_deg"]), camera=cfg["camera"],
                   files={"place_db": "place-db.npz", "landmarks": "landmarks.json", "footprint": "footprint.json"},
                   built={"command": "tests/test_street_map.py"}, stats={})
    return out, street


@pytest.fixture(scope="module")
def street_image():
    world = build_world(0)
    area = world.areas[0]
    e, n = area.to_enu(0.0, -1.0)                   # a sidewalk, in the street's (the world's) frame
    frame = Renderer(world).render(CameraPose(float(e), float(n), 1.25, area.heading_of(+1)), Conditions(),
                                   rng=np.random.default_rng(0))
    return cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR), (float(e), float(n))


def test_on_its_own_street_the_regressors_are_kept_and_answer_in_the_maps_frame(tmp_path, street_image):
    map_dir, street = _map_of(tmp_path, "street", (0.0, 0.0))
    suite = LocalizationSuite(find_suite(MODELS), map_dir=map_dir, methods=("edge_cnn", "cnn"))
    assert suite.map_of_street and suite.place_bound_left_out == []
    assert suite.methods == ["cnn", "edge_cnn"]
    image, (e, n) = street_image
    est = suite.localize(image).estimates
    own = LocalizationSuite(find_suite(MODELS), methods=("edge_cnn", "cnn")).localize(image).estimates
    for key in ("edge_cnn", "cnn"):
        x, y = est[key], own[key]
        # the same place on the earth as on the models' own street, in the map's frame
        assert np.allclose((x.latitude, x.longitude), (y.latitude, y.longitude), atol=1e-9)
        assert np.allclose(geodetic_to_local(x.latitude, x.longitude, suite.datum), (x.east_m, x.north_m), atol=1e-6)
    # the edge CNN regresses the street's ENU, turned into the map's: left as it was, it would be
    # off by the frames' shift (30 m east, 5 m south of the map's origin)
    x, y = est["edge_cnn"], own["edge_cnn"]
    shift = geodetic_to_local(street.lat_deg, street.lon_deg, suite.datum)
    assert np.hypot(*shift) > 25.0
    assert np.allclose((x.east_m - y.east_m, x.north_m - y.north_m), shift, atol=0.05)
    assert np.hypot(y.east_m - e, y.north_m - n) < 40.0      # and it is of this street (a sanity bound)


def test_a_map_of_another_place_leaves_the_street_regressors_out(tmp_path):
    map_dir, _ = _map_of(tmp_path, "elsewhere", (5000.0, 0.0))
    suite = LocalizationSuite(find_suite(MODELS), map_dir=map_dir, methods=("edge_cnn", "cnn", "place"))
    assert not suite.map_of_street
    assert suite.place_bound_left_out == ["cnn", "edge_cnn"] and suite.methods == ["place"]
    assert suite.edge_cnn is None
