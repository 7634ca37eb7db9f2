"""What ``edge run`` needs of the machine before it starts, checked without side effects.

:func:`start_problems` runs at every start (``Service`` refuses on any) and in
``edge run --check``: the camera, GPS and I2C devices, the compass calibration, the models
folder and its manifest, the map, and the folders the outputs write into. :func:`probe_problems`
is ``--check``'s alone: it opens what start would open (loads the models, reads a camera frame,
binds the TCP ports, asks the compass chip who it is), so it may find a device busy with the
running service. Every problem is one line that names its key.
"""

from __future__ import annotations

import json
import os
import socket
import stat
from pathlib import Path

from .config import LoopConfig
from .sinkspec import parse_sink_spec


def _serial_problem(path: str) -> str | None:
    """Why ``path`` cannot serve as a serial port (None where it can): opened read-write without
    becoming the controlling terminal, and a terminal (``/dev/null`` is a character device too)."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except PermissionError:
        return f"{path}: permission denied (is the service's user in the dialout group?)"
    except OSError as exc:
        return f"{path}: cannot be opened ({exc.strerror})"
    try:
        return None if os.isatty(fd) else f"{path} is not a serial port (not a terminal)"
    finally:
        os.close(fd)


def _char_device(path: str) -> bool:
    try:
        return stat.S_ISCHR(os.stat(path).st_mode)
    except OSError:
        return False


def _writable_target(key: str, path: str, what: str) -> str | None:
    """Why ``path`` cannot be written (created or appended), or None."""
    p = Path(path)
    folder = p.parent
    if not folder.is_dir():
        return f"{key} {path}: the folder {folder} does not exist"
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"{key} {path}: the folder {folder} is not writable"
    if what == "pty":
        if p.exists() and not p.is_symlink():
            return f"{key} {path}: exists and is not a symlink; the pty sink never replaces it"
    elif p.exists() and not (p.is_file() and os.access(p, os.W_OK)):
        return f"{key} {path}: not a writable file"
    return None


def _camera(cfg: LoopConfig) -> list[str]:
    src = cfg.camera.source
    if not src:
        return ["camera.source is not set"]
    if src.startswith("gst:"):
        return [] if src[4:].strip() else ["camera.source 'gst:' names no pipeline"]
    p = Path(src)
    if not p.exists():
        return [f"camera.source {src}: no such device or file"]
    if _char_device(src) or (p.is_file() and os.access(p, os.R_OK)):
        return []
    return [f"camera.source {src}: neither a camera device nor a readable video file"]


def _gps(cfg: LoopConfig) -> list[str]:
    port = cfg.gps.port
    if not port:
        return ["gps.port is not set"]
    if not Path(port).exists():
        return [f"gps.port {port}: no such device"]
    if not _char_device(port):
        return [f"gps.port {port}: not a serial device (a character device)"]
    problem = _serial_problem(port)
    return [f"gps.port {problem}"] if problem else []


def _compass(cfg: LoopConfig) -> list[str]:
    c, problems = cfg.compass, []
    if c.bus != "emulated" and not _char_device(f"/dev/i2c-{c.bus}"):
        problems.append(f"compass.bus {c.bus}: no /dev/i2c-{c.bus}")
    if c.calibration:
        from ..compass.calibration import CompassCalibration

        p = Path(c.calibration)
        if not p.is_file():
            problems.append(f"compass.calibration {c.calibration}: {'not a file' if p.exists() else 'no such file'}")
        else:
            try:
                CompassCalibration.from_json(json.loads(p.read_text()))
            except (OSError, UnicodeDecodeError, ValueError) as exc:
                problems.append(f"compass.calibration {c.calibration}: {exc}")
    return problems


def _models(cfg: LoopConfig) -> list[str]:
    from ..detection.manifest import entry_for, load_manifest, manifest_path_for
    from ..localization.suite import PAPER_METHODS, find_suite, member_files

    models = cfg.vision.models
    if not Path(models).is_dir():
        return [f"vision.models {models}: no such folder"]
    try:
        suite = find_suite(models)
        load_manifest(manifest_path_for(suite))
        entry_for(suite)
        members = json.loads(Path(suite).read_text())
        files = member_files(suite, {**members["models"], "landmark_map": members["landmark_map"]},
                             cfg.vision.precision)
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        return [f"vision.models {models}: {exc}"]
    # every member the street's methods load, whether this configuration's methods use it or not
    # (a map with structure needs none of them: a folder that breaks on a change of methods is
    # refused now, not then); the paper's may be left out
    missing = [f"{key} ({f.name})" for key, f in files.items() if key not in PAPER_METHODS and not f.is_file()]
    if missing:
        return [f"vision.models {models}: the suite's members missing: {', '.join(missing)}"]
    return []


def _map(cfg: LoopConfig) -> list[str]:
    if not cfg.vision.map:
        return []
    from ..map.folder import MapError, MapFolder

    try:
        MapFolder.load(cfg.vision.map)
    except MapError as exc:
        return [f"vision.map: {exc}"]
    return []


def _outputs(cfg: LoopConfig) -> list[str]:
    o, problems = cfg.output, []
    if not o.nmea and not o.mcap:
        problems.append("output: neither output.nmea nor output.mcap is set: the service would publish nothing")
    for spec in o.nmea:
        s = parse_sink_spec(spec)                    # well formed: the configuration checked it
        key = f"output.nmea {spec!r}:"
        if s.kind == "serial":
            if not Path(s.path).exists():
                problems.append(f"{key} no such serial device")
            elif not _char_device(s.path):
                problems.append(f"{key} {s.path} is not a serial device (a character device)")
            elif problem := _serial_problem(s.path):
                problems.append(f"{key} {problem}")
        elif s.kind in ("pty", "file"):
            problem = _writable_target("output.nmea", s.path, s.kind)
            if problem:
                problems.append(problem)
    if o.mcap:
        problem = _writable_target("output.mcap", o.mcap, "file")
        if problem:
            problems.append(problem)
    return problems


def start_problems(cfg: LoopConfig) -> list[str]:
    """Every reason start would fail on this machine (empty: it can start)."""
    return [*_camera(cfg), *_gps(cfg), *_compass(cfg), *_imu(cfg), *_models(cfg), *_map(cfg), *_outputs(cfg)]


def _probe_vision(cfg: LoopConfig) -> list[str]:
    from ..map.folder import MapError
    from .vision import VisionStage

    try:
        VisionStage(cfg.vision)
    except MapError as exc:
        return [f"vision.map: {exc}"]
    except Exception as exc:          # a probe reports whatever loading does, in one line
        return [f"vision.models {cfg.vision.models}: cannot load: {type(exc).__name__}: {exc}"]
    return []


def _probe_camera(cfg: LoopConfig) -> list[str]:
    from .sources import open_capture

    try:
        cap = open_capture(cfg.camera.source, cfg.camera.rate_hz)
    except OSError:
        return [f"camera.source {cfg.camera.source}: cannot open"]
    except Exception as exc:          # a probe reports whatever opening does, in one line
        return [f"camera.source {cfg.camera.source}: cannot open: {type(exc).__name__}: {exc}"]
    try:
        ok, _ = cap.read()
    finally:
        cap.release()
    return [] if ok else [f"camera.source {cfg.camera.source}: opens but gives no frame"]


def _probe_tcp(cfg: LoopConfig) -> list[str]:
    problems = []
    for spec in cfg.output.nmea:
        s = parse_sink_spec(spec)
        if s.kind == "tcp":
            try:
                socket.create_server(("127.0.0.1", s.port)).close()
            except OSError as exc:
                problems.append(f"output.nmea {spec!r}: cannot listen on port {s.port}: {exc.strerror or exc}")
    return problems


def _probe_compass(cfg: LoopConfig) -> list[str]:
    c = cfg.compass
    if c.bus == "emulated":
        return []
    from smbus2 import SMBus

    from firmware_bridge.compass import make_driver

    try:
        with SMBus(int(c.bus)) as bus:
            options = {"rate_hz": c.rate_hz, **({"address": c.address} if c.address else {})}
            if not make_driver(c.chip, bus, **options).identify():
                return [f"compass.chip {c.chip}: no {c.chip} answers on bus {c.bus}"]
    except Exception as exc:
        return [f"compass.bus {c.bus}: {c.chip} does not answer: {exc}"]
    return []


def _imu(cfg: LoopConfig) -> list[str]:
    c = cfg.imu
    if c.fitted and c.bus != "emulated" and not _char_device(f"/dev/i2c-{c.bus}"):
        return [f"imu.bus {c.bus}: no /dev/i2c-{c.bus}"]
    return []


def _probe_imu(cfg: LoopConfig) -> list[str]:
    c = cfg.imu
    if not c.fitted or c.bus == "emulated":
        return []
    from smbus2 import SMBus

    from firmware_bridge.imu import make_accel_driver

    try:
        with SMBus(int(c.bus)) as bus:
            options = {"rate_hz": c.rate_hz, "range_g": c.range_g, **({"address": c.address} if c.address else {})}
            if not make_accel_driver(c.chip, bus, **options).identify():
                return [f"imu.chip {c.chip}: no {c.chip} answers on bus {c.bus}"]
    except Exception as exc:
        return [f"imu.bus {c.bus}: {c.chip} does not answer: {exc}"]
    return []


def probe_problems(cfg: LoopConfig) -> list[str]:
    """``edge run --check``'s probes, run once :func:`start_problems` found nothing: what opening
    each part would say (loading the models takes a second or two)."""
    return [*_probe_camera(cfg), *_probe_compass(cfg), *_probe_imu(cfg), *_probe_tcp(cfg), *_probe_vision(cfg)]
