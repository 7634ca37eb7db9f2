"""Issue 14, item 7: bad configurations and malformed manifests are refused by ``edge run --check``
with one line naming the key, start refuses them the same way, and nothing gives a traceback.

The table feeds each kind of bad configuration the issue implies (wrong types, out-of-range
numbers, nan and inf, unknown sinks, ``tcp:99999``, ``serial:/dev/x@0``, missing files, folders
and devices, malformed ``manifest.json`` and ``map.json``, inconsistent settings) through the real
CLI in-process, on a configuration that passes as it is (a video file camera, a pseudo-terminal
GPS, the emulated compass, the shipped models)."""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge.detection.manifest import ManifestError, entry_for, load_manifest
from edge.geodesy import Datum
from edge.loop.config import CHOICES, LoopConfig, range_of
from edge.map.folder import MapError, MapFolder, write_manifest
from edge_tools.faults.config import fuzz, to_toml
from tests.cli_runner import run_cli

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"
SUITE = "localization-sim.json"


@dataclasses.dataclass
class Rig:
    tmp: Path
    base: dict
    gps_port: str
    n: int = 0

    def write(self, raw: dict | str, name: str = "") -> Path:
        self.n += 1
        path = self.tmp / f"{name or 'case'}-{self.n}.toml"
        path.write_text(raw if isinstance(raw, str) else to_toml(raw))
        return path


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("config-faults")
    video = tmp / "camera.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
    for i in range(5):
        writer.write(np.full((48, 64, 3), 40 * i, np.uint8))
    writer.release()
    master, slave = os.openpty()
    base = {"camera": {"source": str(video), "rate_hz": 10.0}, "gps": {"port": os.ttyname(slave)},
            "compass": {"bus": "emulated"}, "vision": {"models": str(MODELS)},
            "output": {"nmea": [f"file:{tmp}/out.nmea", f"pty:{tmp}/gps-out"], "mcap": str(tmp / "run.mcap")}}
    yield Rig(tmp, base, os.ttyname(slave))
    os.close(master)
    os.close(slave)


def with_(rig: Rig, **sections) -> dict:
    """The base configuration with ``section={key: value}`` merged in (a value of DROP removes it)."""
    raw = copy.deepcopy(rig.base)
    for section, values in sections.items():
        if not isinstance(values, dict):
            raw[section] = values
            continue
        target = raw.setdefault(section, {})
        for k, v in values.items():
            if v is DROP:
                target.pop(k, None)
            else:
                target[k] = v
    return raw


DROP = object()


# -- the models folders and maps the table points at ------------------------------------------------
def models_variant(rig: Rig, name: str, change) -> str:
    """A models folder with the suite file and a manifest that ``change(manifest)`` returns."""
    folder = rig.tmp / f"models-{name}"
    if not folder.exists():
        folder.mkdir()
        shutil.copy(MODELS / SUITE, folder / SUITE)
        manifest = json.loads((MODELS / "manifest.json").read_text())
        (folder / "manifest.json").write_text(json.dumps(change(manifest)))
    return str(folder)


def suite_index(manifest: dict) -> int:
    return next(i for i, e in enumerate(manifest["models"]) if e["file"] == SUITE)


def other_index(manifest: dict) -> int:
    return next(i for i, e in enumerate(manifest["models"]) if e["file"] != SUITE)


def set_entry(key, value, which=other_index):
    def change(m):
        m["models"][which(m)][key] = value
        return m
    return change


def make_map(folder: Path) -> Path:
    """A small map folder that loads (its place database and landmarks are placeholders)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "place-db.npz").write_bytes(b"placeholder")
    (folder / "landmarks.json").write_text("[]")
    (folder / "footprint.json").write_text(json.dumps({"radius_m": 15.0, "keyframes_en": [[0.0, 0.0], [10.0, 0.0]]}))
    write_manifest(folder, name="test", datum=Datum(35.7, 139.5, 60.0), declination_deg=-7.6,
                   camera={"fx": 300.0, "fy": 300.0, "cx": 160.0, "cy": 120.0, "width": 320, "height": 240},
                   files={"place_db": "place-db.npz", "landmarks": "landmarks.json", "footprint": "footprint.json"},
                   built={"command": "test"}, stats={"georegistration_sigma_m": 1.0})
    return folder


def map_variant(root: Path, name: str, change) -> Path:
    folder = make_map(root / f"map-{name}")
    path = folder / "map.json"
    man = json.loads(path.read_text())
    out = change(man, folder)
    path.write_text(out if isinstance(out, str) else json.dumps(out))
    return folder


def _set(path: str, value):
    def change(man, folder):
        *parents, last = path.split(".")
        target = man
        for p in parents:
            target = target[p]
        if value is DROP:
            del target[last]
        else:
            target[last] = value
        return man
    return change


def _bad_footprint(man, folder):
    from edge.map.folder import file_entry

    (folder / "footprint.json").write_text('{"radius_m": 15, "keyframes_en": "here"}')
    man["files"]["footprint"] = file_entry(folder / "footprint.json")
    return man


MAP_CASES = [      # (name, change, what the one-line error names)
    ("a-list", lambda man, folder: [man], "format"),
    ("files-a-list", _set("files", []), "files"),
    ("entry-a-string", _set("files.landmarks", "landmarks.json"), "files.landmarks"),
    ("sha-not-hex", _set("files.landmarks.sha256", "z" * 64), "files.landmarks.sha256"),
    ("sha-short", _set("files.place_db.sha256", "abc"), "files.place_db.sha256"),
    ("negative-bytes", _set("files.place_db.bytes", -5), "files.place_db.bytes"),
    ("wrong-bytes", _set("files.place_db.bytes", 3), "bytes"),
    ("file-outside", _set("files.footprint.file", "../footprint.json"), "files.footprint.file"),
    ("file-missing", _set("files.landmarks.file", "gone.json"), "gone.json"),
    ("datum-a-list", _set("datum", [35.7, 139.5]), "datum"),
    ("latitude-95", _set("datum.lat_deg", 95), "datum.lat_deg"),
    ("latitude-a-string", _set("datum.lat_deg", "35.7"), "datum.lat_deg"),
    ("no-declination", _set("declination_deg", DROP), "declination_deg"),
    ("declination-nan", lambda man, folder: json.dumps(man).replace('"declination_deg": -7.6',
                                                                    '"declination_deg": NaN'), "declination_deg"),
    ("camera-a-list", _set("camera", [300, 300]), "camera"),
    ("fx-negative", _set("camera.fx", -300.0), "camera.fx"),
    ("width-fractional", _set("camera.width", 320.5), "camera.width"),
    ("stats-a-list", _set("stats", []), "stats"),
    ("georegistration-a-string", _set("stats.georegistration_sigma_m", "small"), "stats.georegistration_sigma_m"),
    ("footprint-malformed", _bad_footprint, "footprint"),
]


@pytest.mark.parametrize("name, change, key", MAP_CASES, ids=[c[0] for c in MAP_CASES])
def test_a_malformed_map_json_is_a_map_error_naming_the_file_and_the_key(tmp_path, name, change, key):
    assert MapFolder.load(make_map(tmp_path / "good")).declination_deg == -7.6
    folder = map_variant(tmp_path, name, change)
    with pytest.raises(MapError) as err:
        MapFolder.load(folder)
    message = str(err.value)
    assert key in message and "\n" not in message
    assert str(folder) in message


MANIFEST_CASES = [      # (name, change, what the one-line error names)
    ("a-list", lambda m: m["models"], "expected a JSON object"),
    ("models-an-object", lambda m: {"models": {}}, "models: expected a list"),
    ("entry-a-string", lambda m: {"models": ["alexnet-sim.fp32.onnx", *m["models"]]}, "models[0]"),
    ("sha-not-hex", set_entry("sha256", "g" * 64), "sha256"),
    ("sha-uppercase", set_entry("sha256", "A" * 64), "sha256"),
    ("sha-a-number", set_entry("sha256", 12), "sha256"),
    ("negative-bytes", set_entry("bytes", -1), "bytes"),
    ("bytes-a-string", set_entry("bytes", "1 MB"), "bytes"),
    ("no-file", set_entry("file", None), "file"),
    ("file-a-path", set_entry("file", "../models/x.onnx"), "file"),
    ("input-a-list", set_entry("input", [1, 3, 227, 227]), "input"),
    ("width-negative", set_entry("input", {"width": -227, "height": 227}), "input.width"),
    ("classes-numbers", set_entry("classes", [1, 2]), "classes"),
    ("listed-twice", lambda m: {"models": m["models"] + m["models"][:1]}, "listed twice"),
    ("suite-not-listed", lambda m: {"models": [e for e in m["models"] if e["file"] != SUITE]}, "not listed"),
    ("suite-wrong-size", set_entry("bytes", 5, suite_index), "bytes"),
]


@pytest.mark.parametrize("name, change, key", MANIFEST_CASES, ids=[c[0] for c in MANIFEST_CASES])
def test_a_malformed_models_manifest_is_one_error_naming_the_file_and_the_key(rig, name, change, key):
    folder = Path(models_variant(rig, name, change))
    with pytest.raises(ValueError) as err:
        entry_for(folder / SUITE)
    message = str(err.value)
    assert key in message and "\n" not in message, message
    if name.startswith("suite-"):          # the manifest is well formed; the suite's entry is not right
        return
    assert "manifest.json" in message
    with pytest.raises(ManifestError):
        load_manifest(folder / "manifest.json")


def test_the_shipped_manifest_is_valid():
    manifest = load_manifest(MODELS / "manifest.json")
    assert len(manifest["models"]) >= 10 and entry_for(MODELS / SUITE)["file"] == SUITE


# -- the table ---------------------------------------------------------------------------------------
def bad_configurations(rig: Rig) -> list[tuple[str, dict | str, str]]:
    """(name, configuration or TOML text, what the one-line error must name)."""
    t = rig.tmp
    calib_dir = t / "calibration-folder"
    calib_dir.mkdir(exist_ok=True)
    (t / "not-json.json").write_text("{offset_ga: 1")
    (t / "not-a-calibration.json").write_text('{"offset_ga": [0, 0]}')
    (t / "regular-file").write_text("not a tty")
    (t / "not-a-video.avi").write_text("not a video")
    (t / "taken").write_text("a file where the pty link would go")
    (t / "empty-models").mkdir(exist_ok=True)
    text = to_toml(rig.base)
    rows = [
        # wrong types
        ("rate-a-string", with_(rig, camera={"rate_hz": "10 Hz"}), "camera.rate_hz"),
        ("baud-fractional", with_(rig, gps={"baud": 4800.5}), "gps.baud"),
        ("bool-a-number", with_(rig, gps={"early_gga": 1}), "gps.early_gga"),
        ("bus-a-number", with_(rig, compass={"bus": 1}), "compass.bus"),
        ("methods-a-string", with_(rig, vision={"methods": "edge"}), "vision.methods"),
        ("nmea-a-string", with_(rig, output={"nmea": f"file:{t}/x.nmea"}), "output.nmea"),
        ("latency-table-a-number", with_(rig, vision={"latency_ms": 5}), "vision.latency_ms"),
        ("section-a-number", with_(rig, camera=5), "[camera]"),
        ("sentences-numbers", with_(rig, output={"sentences": [1, 2]}), "output.sentences"),
        ("threads-a-bool", with_(rig, vision={"threads": True}), "vision.threads"),
        ("rate-a-date", text.replace("rate_hz = 10.0", "rate_hz = 1979-05-27"), "camera.rate_hz"),
        # out of range, nan, inf
        ("rate-zero", with_(rig, camera={"rate_hz": 0}), "camera.rate_hz"),
        ("rate-negative", with_(rig, camera={"rate_hz": -10.0}), "camera.rate_hz"),
        ("rate-nan", with_(rig, camera={"rate_hz": float("nan")}), "camera.rate_hz"),
        ("output-rate-inf", with_(rig, output={"rate_hz": float("inf")}), "output.rate_hz"),
        ("budget-minus-inf", with_(rig, vision={"budget_ms": float("-inf")}), "vision.budget_ms"),
        ("rate-1e400", text.replace("rate_hz = 10.0", "rate_hz = 1e400"), "camera.rate_hz"),
        ("latency-negative", with_(rig, gps={"latency_s": -0.1}), "gps.latency_s"),
        ("uere-zero", with_(rig, gps={"uere_m": 0}), "gps.uere_m"),
        ("compass-sigma-nan", with_(rig, compass={"sigma_deg": float("nan")}), "compass.sigma_deg"),
        ("initial-sigma-negative", with_(rig, filter={"initial_sigma_m": -1.0}), "filter.initial_sigma_m"),
        ("hdop-nan", with_(rig, health={"hdop_degraded": float("nan")}), "health.hdop_degraded"),
        ("satellites-negative", with_(rig, health={"min_satellites": -5}), "health.min_satellites"),
        ("disagree-zero", with_(rig, health={"vision_disagree_sigma": 0}), "health.vision_disagree_sigma"),
        ("stage-latency-nan", with_(rig, vision={"latency_ms": {"detector": float("nan")}}), "vision.latency_ms.detector"),
        ("stage-latency-inf", with_(rig, vision={"latency_ms": {"place": float("inf")}}), "vision.latency_ms.place"),
        ("emulated-heading-huge", with_(rig, compass={"emulated_heading_deg": 1e9}), "compass.emulated_heading_deg"),
        ("satellites-100", with_(rig, output={"vision_satellites": 100}), "output.vision_satellites"),
        ("threads-zero", with_(rig, vision={"threads": 0}), "vision.threads"),
        ("gate-above-one", with_(rig, filter={"gate_gps": 1.5}), "filter.gate_gps"),
        ("declination-90", with_(rig, compass={"declination_deg": 90}), "compass.declination_deg"),
        ("huge-integer", text.replace("rate_hz = 10.0", "rate_hz = 1" + "0" * 400), "camera.rate_hz"),
        # sinks
        ("sink-udp", with_(rig, output={"nmea": ["udp:9"]}), "udp:9"),
        ("tcp-99999", with_(rig, output={"nmea": ["tcp:99999"]}), "tcp:99999"),
        ("tcp-abc", with_(rig, output={"nmea": ["tcp:abc"]}), "tcp:abc"),
        ("tcp-zero", with_(rig, output={"nmea": ["tcp:0"]}), "tcp:0"),
        ("tcp-empty", with_(rig, output={"nmea": ["tcp:"]}), "'tcp:'"),
        ("serial-baud-zero", with_(rig, output={"nmea": ["serial:/dev/x@0"]}), "serial:/dev/x@0"),
        ("serial-no-device", with_(rig, output={"nmea": ["serial:"]}), "'serial:'"),
        ("serial-only-baud", with_(rig, output={"nmea": ["serial:@9600"]}), "serial:@9600"),
        ("serial-baud-letters", with_(rig, output={"nmea": ["serial:/dev/ttyS1@96OO"]}), "96OO"),
        ("serial-baud-odd", with_(rig, output={"nmea": ["serial:/dev/ttyS1@12345"]}), "@12345"),
        ("pty-no-path", with_(rig, output={"nmea": ["pty:"]}), "'pty:'"),
        ("file-no-path", with_(rig, output={"nmea": ["file:"]}), "'file:'"),
        ("sink-empty", with_(rig, output={"nmea": [""]}), "output.nmea"),
        ("sink-nul", with_(rig, output={"nmea": ["file:/tmp/a\0b"]}), "output.nmea"),
        ("sink-twice", with_(rig, output={"nmea": [f"file:{t}/x.nmea", f"file:{t}/x.nmea"]}), "same place"),
        ("sink-onto-gps", with_(rig, output={"nmea": [f"pty:{rig.gps_port}"]}), "onto an input"),
        ("sink-is-mcap", with_(rig, output={"nmea": [f"file:{t}/run.mcap"]}), "output.mcap"),
        # choices, names
        ("chip-unknown", with_(rig, compass={"chip": "hmc5983"}), "compass.chip"),
        ("address-200", with_(rig, compass={"address": 200}), "compass.address"),
        ("address-reserved", with_(rig, compass={"address": 1}), "compass.address"),
        ("address-not-emulated", with_(rig, compass={"address": 0x0D}), "compass.address"),
        ("bus-a-name", with_(rig, compass={"bus": "i2c-1"}), "compass.bus"),
        ("bus-empty", with_(rig, compass={"bus": ""}), "compass.bus"),
        ("gps-baud-odd", with_(rig, gps={"baud": 12345}), "gps.baud"),
        ("talker-xx", with_(rig, output={"talker": "XX"}), "output.talker"),
        ("sentence-zda", with_(rig, output={"sentences": ["GGA", "ZDA"]}), "output.sentences"),
        ("sentences-none", with_(rig, output={"sentences": []}), "output.sentences"),
        ("precision-fp16", with_(rig, vision={"precision": "fp16"}), "vision.precision"),
        ("section-misspelt", with_(rig, vison={}), "[vison]"),
        ("key-misspelt", with_(rig, output={"rate": 5}), "output.rate"),
        ("models-empty", with_(rig, vision={"models": ""}), "vision.models"),
        # settings that are each fine but not together
        ("qmc-at-75-hz", with_(rig, compass={"chip": "qmc5883l"}), "compass.rate_hz"),
        ("hdop-suspect-above-degraded", with_(rig, health={"hdop_suspect": 6.0}), "hdop_suspect"),
        ("sigma-suspect-above-degraded", with_(rig, health={"sigma_suspect_m": 20.0}), "sigma_suspect_m"),
        ("gate-fails-above-window", with_(rig, compass_health={"gate_fail_disturbed": 20}),
         "compass_health.gate_fail_disturbed"),
        ("init-support-below-support", with_(rig, vision={"init_min_support": 2}), "vision.init_min_support"),
        ("min-sigma-above-max", with_(rig, vision={"min_sigma_m": 10.0}), "vision.min_sigma_m"),
        ("history-too-short", with_(rig, filter={"history_s": 1.0}), "filter.history_s"),
        ("max-age-under-the-quiet-line", with_(rig, gps={"max_age_s": 0.2}), "gps.max_age_s"),
        # a character device that is no serial port: start would fail configuring it
        ("gps-port-dev-null", with_(rig, gps={"port": "/dev/null"}), "gps.port"),
        ("serial-out-dev-null", with_(rig, output={"nmea": ["serial:/dev/null@9600"]}), "output.nmea"),
        # files, folders and devices
        ("models-missing", with_(rig, vision={"models": str(t / "no-models")}), "vision.models"),
        ("models-no-suite", with_(rig, vision={"models": str(t / "empty-models")}), "vision.models"),
        ("models-member-missing", with_(rig, vision={"models": models_variant(rig, "members-missing", lambda m: m)}),
         "vision.models"),
        *[(f"manifest-{name}", with_(rig, vision={"models": models_variant(rig, name, change)}), "vision.models")
          for name, change, _ in MANIFEST_CASES],
        ("map-missing", with_(rig, vision={"map": str(t / "no-map")}), "vision.map"),
        *[(f"map-{name}", with_(rig, vision={"map": str(map_variant(t / f"maps-{name}", name, change))}), "vision.map")
          for name, change, _ in MAP_CASES[:6]],
        ("calibration-missing", with_(rig, compass={"calibration": str(t / "no.json")}), "compass.calibration"),
        ("calibration-a-folder", with_(rig, compass={"calibration": str(calib_dir)}), "compass.calibration"),
        ("calibration-not-json", with_(rig, compass={"calibration": str(t / "not-json.json")}), "compass.calibration"),
        ("calibration-incomplete", with_(rig, compass={"calibration": str(t / "not-a-calibration.json")}),
         "compass.calibration"),
        ("camera-missing", with_(rig, camera={"source": str(t / "no.avi")}), "camera.source"),
        ("camera-unset", with_(rig, camera={"source": DROP}), "camera.source"),
        ("camera-a-folder", with_(rig, camera={"source": str(t)}), "camera.source"),
        ("camera-not-a-video", with_(rig, camera={"source": str(t / "not-a-video.avi")}), "camera.source"),
        ("camera-no-device", with_(rig, camera={"source": "/dev/video97"}), "camera.source"),
        ("gps-missing", with_(rig, gps={"port": "/dev/ttyNOPE"}), "gps.port"),
        ("gps-unset", with_(rig, gps={"port": DROP}), "gps.port"),
        ("gps-a-regular-file", with_(rig, gps={"port": str(t / "regular-file")}), "gps.port"),
        ("i2c-bus-absent", with_(rig, compass={"bus": "97"}), "compass.bus"),
        ("output-folder-missing", with_(rig, output={"nmea": [f"file:{t}/no/out.nmea"]}), "output.nmea"),
        ("pty-folder-missing", with_(rig, output={"nmea": [f"pty:{t}/no/gps"]}), "output.nmea"),
        ("pty-over-a-file", with_(rig, output={"nmea": [f"pty:{t}/taken"]}), "output.nmea"),
        ("file-a-folder", with_(rig, output={"nmea": [f"file:{t}"]}), "output.nmea"),
        ("serial-out-missing", with_(rig, output={"nmea": ["serial:/dev/ttyNOPE@115200"]}), "no such serial"),
        ("serial-out-a-file", with_(rig, output={"nmea": [f"serial:{t}/regular-file@115200"]}), "not a serial"),
        ("serial-line-too-slow", with_(rig, output={"nmea": ["serial:/dev/null@4800"]}), "4800 baud"),
        ("mcap-folder-missing", with_(rig, output={"mcap": str(t / "no" / "run.mcap")}), "output.mcap"),
        ("mcap-a-folder", with_(rig, output={"mcap": str(t)}), "output.mcap"),
        ("outputs-none", with_(rig, output={"nmea": [], "mcap": ""}), "publish nothing"),
        ("output-section-empty", {**copy.deepcopy(rig.base), "output": {}}, "publish nothing"),
        # the file itself
        ("toml-syntax", text + "\nrate_hz = 10 Hz\n", "not valid TOML"),
        ("toml-key-twice", text.replace("rate_hz = 10.0", "rate_hz = 10.0\nrate_hz = 5.0"), "not valid TOML"),
        ("toml-nested-deep", "x = " + "[" * 5000, "not valid TOML"),
    ]
    return rows


def _check(rig: Rig, path: Path, capsys, *extra) -> tuple[int, list[str]]:
    capsys.readouterr()
    rc, _ = run_cli(["run", "--config", path, *extra])
    return rc, capsys.readouterr().err.strip().splitlines()


def test_the_base_configuration_passes_the_check(rig, capsys):
    rc, lines = _check(rig, rig.write(rig.base, "base"), capsys, "--check")
    assert rc == 0 and lines == [f"edge run: {rig.tmp}/base-{rig.n}.toml is valid and every device is present"]


def test_every_bad_configuration_is_refused_by_check_in_one_line_naming_the_key(rig, capsys):
    rows = bad_configurations(rig)
    assert len(rows) >= 100
    wrong = []
    for name, raw, key in rows:
        rc, lines = _check(rig, rig.write(raw, name), capsys, "--check")
        if rc != 2 or len(lines) != 1 or not lines[0].startswith("edge run: ") or key not in lines[0]:
            wrong.append((name, rc, lines))
    assert not wrong, "\n".join(map(repr, wrong))


def test_a_missing_unreadable_or_undecodable_file_is_one_line(rig, capsys):
    bad = rig.tmp / "latin1.toml"
    bad.write_bytes(b"[camera]\nsource = \"caf\xe9\"\n")
    for path, words in ((rig.tmp / "absent.toml", "no such configuration file"), (rig.tmp, "cannot read"),
                        (bad, "cannot read")):
        rc, lines = _check(rig, path, capsys, "--check")
        assert rc == 2 and len(lines) == 1 and words in lines[0], lines


def test_a_busy_tcp_port_is_found_by_the_check(rig, capsys):
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        rc, lines = _check(rig, rig.write(with_(rig, output={"nmea": [f"tcp:{port}"]})), capsys, "--check")
    assert rc == 2 and len(lines) == 1 and f"tcp:{port}" in lines[0] and "cannot listen" in lines[0]


def test_a_bad_map_option_is_checked_like_the_key(rig, capsys):
    rc, lines = _check(rig, rig.write(rig.base), capsys, "--check", "--map", str(rig.tmp / "no-map"))
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("edge run: vision.map: ")


def test_an_empty_map_option_picks_the_models_own_street(rig, capsys):
    """``--map ''`` overrides the configured map (here one that is not there) with none: the
    models' own street, which the check loads."""
    path = rig.write(with_(rig, vision={"models": str(MODELS), "map": str(rig.tmp / "no-map")}))
    rc, lines = _check(rig, path, capsys, "--check")
    assert rc == 2 and lines[0].startswith("edge run: vision.map: "), lines
    rc, lines = _check(rig, path, capsys, "--check", "--map", "")
    assert rc == 0 and lines == [f"edge run: {path} is valid and every device is present"], lines


START_SAMPLE = ("tcp-99999", "serial-baud-zero", "qmc-at-75-hz", "rate-nan", "stage-latency-nan", "sink-twice",
                "manifest-sha-not-hex", "manifest-a-list", "map-sha-not-hex", "calibration-not-json",
                "calibration-incomplete", "output-folder-missing", "pty-over-a-file", "mcap-folder-missing",
                "gps-a-regular-file", "outputs-none", "toml-syntax")


def test_start_refuses_the_same_configurations_with_the_same_line(rig, capsys):
    """Start runs the checks that --check runs (--check only adds its probes)."""
    rows = {name: (raw, key) for name, raw, key in bad_configurations(rig)}
    for name in START_SAMPLE:
        path = rig.write(rows[name][0], name)
        checked = _check(rig, path, capsys, "--check")
        started = _check(rig, path, capsys, "--duration", "0.2")
        assert started == checked and started[0] == 2 and rows[name][1] in started[1][0], (name, started)


@pytest.mark.slow              # starts edge processes
@pytest.mark.parametrize("name, patch", [
    ("tcp-99999", {"output": {"nmea": ["tcp:99999"]}}),
    ("manifest-negative-bytes", None),
])
def test_edge_run_in_a_real_process_says_one_line_and_exits_2(rig, name, patch):
    raw = with_(rig, **patch) if patch else \
        with_(rig, vision={"models": models_variant(rig, "negative-bytes", set_entry("bytes", -1))})
    path = rig.write(raw, name)
    r = subprocess.run([sys.executable, "-m", "edge_cli.main", "run", "--config", str(path), "--duration", "1"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert ("tcp:99999" if patch else "models[0].bytes") in lines[0]


# -- the ranges, once, and the fuzzer against them ---------------------------------------------------
def test_every_numeric_key_has_a_range():
    """RANGES covers every number of the configuration (a new key needs its documented range)."""
    cfg = LoopConfig()
    missing = []
    for section in dataclasses.fields(cfg):
        for f in dataclasses.fields(getattr(cfg, section.name)):
            v = getattr(getattr(cfg, section.name), f.name)
            names = [f"{section.name}.{f.name}.{k}" for k in v] if isinstance(v, dict) else [f"{section.name}.{f.name}"]
            if isinstance(v, dict) or (isinstance(v, (int, float)) and not isinstance(v, bool)):
                missing += [n for n in names if range_of(n) is None and n not in CHOICES]
    assert not missing


@pytest.mark.slow              # ten seconds of fuzzing: the whole suite's, not the quick pass's
def test_the_config_fuzzer_finds_no_crash_hang_or_wrong_accept():
    report = fuzz(seed=14, budget_s=10.0)
    assert report.clean, report.examples
    assert report.inputs >= 2000


def test_a_suite_file_of_the_wrong_shape_with_a_matching_manifest_is_one_error(tmp_path):
    """The manifest's sha256 matches (the user edited both): the suite's own shape is checked."""
    import hashlib

    from edge.localization.suite import LocalizationSuite

    suite = json.loads((MODELS / SUITE).read_text())
    del suite["models"]
    data = json.dumps(suite).encode()
    (tmp_path / SUITE).write_bytes(data)
    manifest = json.loads((MODELS / "manifest.json").read_text())
    entry = manifest["models"][suite_index(manifest)]
    entry["sha256"], entry["bytes"] = hashlib.sha256(data).hexdigest(), len(data)
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="malformed suite file") as exc:
        LocalizationSuite(tmp_path / SUITE)
    assert SUITE in str(exc.value) and "\n" not in str(exc.value)
