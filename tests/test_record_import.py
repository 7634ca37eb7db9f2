"""Recording from devices, importing a GoPro clip and a user's labelled photos."""

from __future__ import annotations

import csv
import json
import threading
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image
from conftest import skip_or_fail

from edge_tools.importers.dataset import import_dataset
from edge_tools.importers.gopro import import_gopro
from edge.lever_arm import LeverArm, session_camera_height_m, session_lever_arm
from edge.record import record
from edge.session.channels import compass_recording, nmea_chunks
from edge.session.reader import SessionReader
from firmware_bridge.compass.recording import CountsRecording, save_counts_csv
from firmware_bridge.nmea.reader import NmeaReader, read_nmea_file
from firmware_bridge.nmea_out.emitter import NmeaEmitter, replay_fixes
from firmware_bridge.nmea_out.sinks import PtySink

PROJECT_LOG = Path(__file__).parent / "data" / "nmea" / "koganei-walk.nmea"


def fixes_of(chunks) -> list:
    reader = NmeaReader()
    for _, data in chunks:
        reader.feed(data)
    reader.flush()
    return reader.take_fixes()


def test_gopro_clip_imports_to_video_gps_and_compass(shared_data, tmp_path):
    clip = shared_data / "video" / "gopro-max-heromode.mp4"
    if not clip.exists():
        skip_or_fail(f"{clip} absent", "SHARED_DATA")
    summary = import_gopro(clip, tmp_path / "gopro.mcap", progress=None)
    assert summary["video_s"] == pytest.approx(10.5, abs=0.3) and summary["frames"] >= 300
    assert 180 <= summary["gps_fixes"] <= 200
    reader = SessionReader(tmp_path / "gopro.mcap")
    fixes = fixes_of(nmea_chunks(reader))
    assert len(fixes) == summary["gps_fixes"]
    assert all(abs(f.lat_deg - 33.13) < 0.01 and abs(f.lon_deg + 117.33) < 0.01 for f in fixes)
    first = next(reader.messages(["/camera/image"]))
    img = cv2.imdecode(np.frombuffer(first.data.data, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (240, 320, 3) and img.std() > 10
    recording, config = compass_recording(reader)
    field_ut = np.linalg.norm(recording.gauss, axis=1) * 100
    assert 20 < np.median(field_ut) < 80  # the earth's field, once the tenths are undone


def _exif_jpeg(path: Path, lat: float, lon: float, direction: float | None, ref: str = "M") -> None:
    def dms(value):
        value = abs(value)
        d = int(value)
        m = int((value - d) * 60)
        s = Fraction((value - d - m / 60) * 3600).limit_denominator(10000)
        return (Fraction(d), Fraction(m), s)

    img = Image.fromarray(np.random.default_rng(1).integers(0, 255, (240, 320, 3), dtype=np.uint8))
    exif = img.getexif()
    gps = {1: "N" if lat >= 0 else "S", 2: dms(lat), 3: "E" if lon >= 0 else "W", 4: dms(lon)}
    if direction is not None:
        gps[16], gps[17] = ref, Fraction(direction).limit_denominator(100)
    exif[0x8825] = gps
    img.save(path, exif=exif)


def test_dataset_import_from_coco_and_exif(tmp_path):
    images = tmp_path / "photos"
    images.mkdir()
    _exif_jpeg(images / "a.jpg", 35.7101, 139.5231, 120.5, "M")
    _exif_jpeg(images / "b.jpg", 35.7102, 139.5233, 10.0, "T")
    _exif_jpeg(images / "c.jpg", -33.5, -70.6, None)
    coco = {"images": [{"id": 1, "file_name": "a.jpg", "width": 320, "height": 240},
                       {"id": 2, "file_name": "b.jpg", "width": 320, "height": 240}],
            "categories": [{"id": 7, "name": "Lawson"}, {"id": 9, "name": "Crossing"}],
            "annotations": [{"id": 1, "image_id": 1, "category_id": 7, "bbox": [10, 20, 30, 40]},
                            {"id": 2, "image_id": 2, "category_id": 9, "bbox": [300, 200, 50, 50]}]}
    (tmp_path / "coco.json").write_text(json.dumps(coco))
    summary = import_dataset(images, tmp_path / "coco.json", tmp_path / "out", declination_deg=-7.6,
                             test_fraction=0.34)
    assert summary["images"] == 3 and summary["geotagged"] == 3 and summary["train"] + summary["test"] == 3
    rows = {r["file"]: r for r in csv.DictReader(open(tmp_path / "out" / "geotags.csv"))}
    assert float(rows["images/a.jpg"]["latitude"]) == pytest.approx(35.7101, abs=1e-6)
    assert float(rows["images/a.jpg"]["compass"]) == pytest.approx(120.5, abs=0.01)
    assert float(rows["images/b.jpg"]["compass"]) == pytest.approx(17.6, abs=0.01)  # true 10 -> magnetic 17.6
    assert float(rows["images/c.jpg"]["longitude"]) == pytest.approx(-70.6, abs=1e-6) and rows["images/c.jpg"]["compass"] == ""
    out = json.loads((tmp_path / "out" / "annotations.json").read_text())
    boxes = {a["image_id"]: a["bbox"] for a in out["annotations"]}
    assert boxes[1] == [10, 20, 30, 40] and boxes[2] == [300, 200, 20, 40]  # clipped to the image


def test_dataset_import_of_real_voc_photos_with_csv_geotags(shared_data, tmp_path):
    signs = shared_data / "road-signs"
    if not signs.is_dir():
        skip_or_fail(f"{signs} absent", "SHARED_DATA")
    tags = tmp_path / "tags.csv"
    with open(tags, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["file", "latitude", "longitude", "compass"])
        for k, p in enumerate(sorted((signs / "images").iterdir())):
            writer.writerow([p.name, 35.71 + k * 1e-5, 139.52, k % 360])
    summary = import_dataset(signs / "images", signs / "annotations", tmp_path / "rs", tags,
                             classes=["speedlimit", "crosswalk", "trafficlight", "stop"])
    assert summary["images"] == 600 and summary["geotagged"] == 600 and summary["boxes"] > 800
    coco = json.loads((tmp_path / "rs" / "annotations.json").read_text())
    import xml.etree.ElementTree as ET

    by_file = {im["file_name"]: im["id"] for im in coco["images"]}
    xml = ET.parse(signs / "annotations" / "road100.xml").getroot()
    image_id = by_file[f"images/{xml.findtext('filename')}"]
    got = sorted(tuple(a["bbox"]) for a in coco["annotations"] if a["image_id"] == image_id)
    want = sorted((float(o.findtext("bndbox/xmin")), float(o.findtext("bndbox/ymin")),
                   float(o.findtext("bndbox/xmax")) - float(o.findtext("bndbox/xmin")),
                   float(o.findtext("bndbox/ymax")) - float(o.findtext("bndbox/ymin"))) for o in xml.iter("object"))
    assert got == want


def test_record_from_a_video_file_a_pty_gps_and_the_emulated_compass(tmp_path, shared_data_or_none):
    video = tmp_path / "cam.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 15, (640, 480))
    for k in range(30):
        frame = np.full((480, 640, 3), 40, np.uint8)
        cv2.circle(frame, (50 + 18 * k, 240), 40, (0, 0, 255), -1)
        writer.write(frame)
    writer.release()
    log = PROJECT_LOG
    if shared_data_or_none is not None and (shared_data_or_none / "nmea" / "gpsd" / "bu353s4.log").exists():
        log = shared_data_or_none / "nmea" / "gpsd" / "bu353s4.log"  # a real receiver's log
    sink = PtySink(tmp_path / "gps")
    emitter = NmeaEmitter([sink], rate_hz=10)
    feeding = threading.Event()
    feeder = threading.Thread(target=replay_fixes, args=(emitter, read_nmea_file(log).fixes, feeding, 4.0),
                              daemon=True)
    feeder.start()
    t = np.arange(0, 10, 1 / 75)
    counts = np.column_stack([200 + 50 * np.cos(t), 50 * np.sin(t), np.full_like(t, -400)]).astype(int)
    save_counts_csv(tmp_path / "compass.csv", CountsRecording(t, counts, 1090.0))
    try:
        stats = record(tmp_path / "rec.mcap", camera=str(video), gps_port=str(tmp_path / "gps"),
                       compass=f"emulated:hmc5883l:{tmp_path / 'compass.csv'}", duration_s=3.0, progress=None,
                       arm=LeverArm(0.25, -0.05), camera_height_m=0.95)
    finally:
        feeding.set()
        feeder.join(5)
        emitter.close()
    info = SessionReader(tmp_path / "rec.mcap").info()
    ch = info["channels"]
    assert ch["/camera/image"]["messages"] == stats.frames == 30
    assert ch["/compass/raw"]["rate_hz"] == pytest.approx(75, rel=0.05) and stats.compass_samples > 150
    fixes = fixes_of(nmea_chunks(SessionReader(tmp_path / "rec.mcap")))
    assert len(fixes) >= 5 and all(f.has_fix for f in fixes)
    recording, config = compass_recording(SessionReader(tmp_path / "rec.mcap"))
    assert config["chip"] == "hmc5883l"
    assert set(np.unique(recording.counts[:, 2])) == {-400}
    assert session_lever_arm(SessionReader(tmp_path / "rec.mcap").metadata) == LeverArm(0.25, -0.05)
    assert session_camera_height_m(SessionReader(tmp_path / "rec.mcap").metadata) == 0.95   # odometry's scale


@pytest.fixture
def shared_data_or_none():
    from edge_tools.paths import shared_data_dir

    path = shared_data_dir()
    return path if path.is_dir() else None
