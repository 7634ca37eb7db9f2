"""The loop's configuration: one TOML file, validated at start with clear errors.

Every key names its unit (``_ms``, ``_s``, ``_hz``, ``_m``, ``_deg``); a key the loop does not
know is an error that suggests the nearest known one (a ``budget_s`` where ``budget_ms`` is
meant is caught, not silently ignored). ``edge replay`` uses the same settings, with the
sources taken from the session instead of devices. Sections and defaults are the dataclasses
below; ``systemd/edge.toml`` is a complete example.
"""

from __future__ import annotations

import dataclasses
import difflib
from dataclasses import dataclass, field
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:         # Python 3.10
    import tomli as tomllib

from ..fusion.compass_health import CompassHealthConfig
from ..fusion.ekf import SENSORS, FilterConfig
from ..fusion.gps_health import HealthConfig


class ConfigError(ValueError):
    """A configuration that the loop refuses, with the key and the reason."""


@dataclass
class CameraConfig:
    source: str = ""            # /dev/videoN, a video file, or "gst:<GStreamer pipeline>"
    rate_hz: float = 10.0       # frames per second asked of the device; a file plays at this rate
    loop_file: bool = False     # a video file starts over at its end (bench and tests)


@dataclass
class GpsConfig:
    port: str = ""              # the receiver's serial device
    baud: int = 0               # 0: detect
    latency_s: float = 0.2      # from a fix's time of validity to its first sentence's arrival
    early_gga: bool = True      # use each GGA as it arrives, not when its epoch completes
                                # (false for a receiver whose GST should set the noise)
    uere_m: float = 5.8         # range error: sigma = HDOP x UERE / sqrt 2 where no GST is sent
    white_fraction: float = 0.4     # of a fix's stated sigma, the part that is white noise (the rest
                                # is the receiver's wandering bias, a state of the filter)
    white_floor_m: float = 0.5  # the least white noise of a fix (per axis)
    min_speed_mps: float = 0.5  # course over ground is used above this speed
    speed_sigma_mps: float = 0.1
    course_sigma_deg: float = 5.0
    plane_far_m: float = 20000.0   # a first fix farther than this from the map's datum: the loop's plane
                                # moves there (the map is of another place; the filter works where it is)


@dataclass
class CompassConfig:
    chip: str = "hmc5883l"      # hmc5883l or qmc5883l
    bus: str = "1"              # the I2C bus number (/dev/i2c-N), or "emulated"
    address: int = 0            # 0: the chip's default
    rate_hz: float = 75.0       # the chip's output rate
    calibration: str = ""       # a calibration JSON (edge calibrate compass)
    declination_deg: float = -7.6   # east positive: true = magnetic + declination
    sigma_deg: float = 2.0      # one sigma of a calibrated heading
    update_hz: float = 10.0     # averaged readings enter the filter at this rate
    emulated_heading_deg: float = 90.0  # bus "emulated": the magnetic heading the emulated chip sees


# each vision stage's latency on the reference machine (2 cores, int8 models; the medians of
# `edge replay --latency measured` on the urban-canyon drive, seed 42), for modelled replay
DEFAULT_STAGE_LATENCY_MS = {"decode": 1.0, "detector": 11.0, "edge_cnn": 1.7, "place": 34.0, "geometric": 2.0,
                            "paper": 60.0}


@dataclass
class VisionConfig:
    models: str = "models"
    map: str = ""               # a map folder (edge map build); empty: the models' own simulated street
    min_support: int = 8        # a fused vision fix needs this frame's place match with this many inliers
                                # (detections alone never confirm a fix)
    init_min_support: int = 40  # ... and this many to place a filter that nothing else placed
    precision: str = "int8"
    threads: int = 2
    methods: list[str] = field(default_factory=lambda: ["edge_cnn", "place", "edge", "landmarks"])
    fuse: str = "landmarks"     # the method whose estimate enters the filter (landmarks: the pose the
                                # mapped landmarks alone fix; the filter only picks the association)
    fuse_fallback: list[str] = field(default_factory=list)   # where it gives none: the first of these
                                # that does (e.g. edge: landmarks with the place fix as prior, both vision's
                                # own; off: along a street its place fixes run 10-30 m off and reset the filter)
    budget_ms: float = 100.0    # the frame budget
    max_rate_hz: float = 2.0    # vision starts at most this often (on the newest frame)
    max_sigma_m: float = 5.0    # vision fixes less certain than this do not enter the filter
    sigma_scale: float = 1.4    # frames half a second apart see the same scene: their errors are
                                # correlated, so each counts as about half an independent fix
    min_sigma_m: float = 0.7
    prior_sigma_floor_m: float = 5.0   # the filter's position as the place shortlist: never tighter
    use_unverified: bool = False   # fuse fixes no landmark confirmed (place recognition alone)?
    unverified_sigma_floor_m: float = 6.0   # a fix no landmark confirms (place recognition alone):
                                # along a street, views 10-20 m apart look alike
    unverified_below_sigma_m: float = 3.0   # unconfirmed fixes are used only while the filter is less certain
    reset_after: int = 3        # this many consistent landmark-confirmed fixes that the gate refuses
    reset_window_s: float = 10.0   # within this time, while GPS is not trusted, move the filter onto vision
    latency: str = "modelled"   # replay: "modelled" (each stage's latency_ms: the same report on any
                                # machine) or "measured" (this machine's, for load studies)
    latency_ms: dict = field(default_factory=lambda: dict(DEFAULT_STAGE_LATENCY_MS))


@dataclass
class OutputConfig:
    nmea: list[str] = field(default_factory=list)   # "pty:PATH", "serial:DEVICE@BAUD", "tcp:PORT", "file:PATH"
    rate_hz: float = 5.0
    talker: str = "GN"
    sentences: list[str] = field(default_factory=lambda: ["GGA", "RMC", "VTG", "GSA", "GST", "HDT"])
    vision_quality: int = 1     # GGA quality of a fix without GPS: 1 for ArduPilot, 6 for dead-reckoning-aware consumers
    vision_satellites: int = 6  # GGA satellites of such a fix (ArduPilot and gpsd want at least 4)
    max_sigma_m: float = 30.0   # a fused sigma above this is sent as no fix
    mcap: str = ""              # an output session (fused fix, detections, health)


@dataclass
class LoopConfig:
    camera: CameraConfig = field(default_factory=CameraConfig)
    gps: GpsConfig = field(default_factory=GpsConfig)
    compass: CompassConfig = field(default_factory=CompassConfig)
    vision: VisionConfig = field(default_factory=VisionConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    health: HealthConfig = field(default_factory=HealthConfig)            # the GPS monitor
    compass_health: CompassHealthConfig = field(default_factory=CompassHealthConfig)
    output: OutputConfig = field(default_factory=OutputConfig)

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


_RANGES = {
    "camera.rate_hz": (1, 60), "gps.uere_m": (0.5, 50), "compass.rate_hz": (0.75, 200),
    "compass.sigma_deg": (0.1, 45), "compass.update_hz": (0.5, 50), "compass.declination_deg": (-60, 60),
    "compass_health.field_tolerance": (0.01, 0.9), "compass_health.recover_s": (0, 120),
    "compass_health.gate_window": (1, 100), "compass_health.gate_fail_disturbed": (1, 100),
    "compass_health.reference_samples": (1, 10000), "gps.white_fraction": (0.05, 1.0), "gps.white_floor_m": (0.0, 20),
    "filter.history_s": (0.0, 10.0), "health.nis_probability": (0.9, 0.999999),
    **{f"filter.gate_{s}": (0.5, 0.999999) for s in SENSORS}, "vision.budget_ms": (10, 2000), "vision.max_rate_hz": (0.1, 30),
    "vision.threads": (1, 64), "vision.max_sigma_m": (0.5, 100), "vision.unverified_sigma_floor_m": (0, 100),
    "vision.sigma_scale": (0.5, 10), "vision.unverified_below_sigma_m": (0, 100), "vision.reset_window_s": (1, 120), "vision.min_sigma_m": (0.0, 20), "vision.prior_sigma_floor_m": (0.5, 50),
    "vision.min_support": (0, 10000), "vision.init_min_support": (0, 10000),
    "gps.latency_s": (0.0, 2.0), "gps.plane_far_m": (1000.0, 2.1e7), "health.recover_s": (0, 120), "health.timeout_s": (0.5, 60), "health.reanchor_s": (1, 600),
    "output.rate_hz": (1, 10), "filter.gps_bias_tau_s": (1, 3600), "filter.gps_bias_sigma_m": (0.1, 100),
    "gps.speed_sigma_mps": (0.01, 10), "gps.course_sigma_deg": (0.1, 90), "gps.min_speed_mps": (0, 10),
    "vision.reset_after": (1, 100), "output.max_sigma_m": (1, 1000), "output.vision_satellites": (0, 99),
    "filter.accel_sigma_mps2": (0.01, 20), "filter.yaw_accel_sigma_radps2": (0.001, 10),
}
_CHOICES = {
    "vision.precision": ("int8", "fp32"), "compass.chip": ("hmc5883l", "qmc5883l"), "output.talker": ("GP", "GN"),
    "output.vision_quality": (1, 6), "vision.latency": ("modelled", "measured"),
}


def _check(section: str, key: str, value, default) -> object:
    name = f"{section}.{key}"
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{name}: expected true or false, not {value!r}")
    elif isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name}: expected a whole number, not {value!r}")
    elif isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            unit = key.rsplit("_", 1)[-1]
            raise ConfigError(f"{name}: expected a number (in {unit}), not {value!r}; units go in the key's name")
        value = float(value)
    elif isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{name}: expected a string, not {value!r}")
    elif isinstance(default, list):
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{name}: expected a list of strings, not {value!r}")
    elif isinstance(default, dict):
        if not isinstance(value, dict):
            raise ConfigError(f"{name}: expected a table, not {value!r}")
        unknown = set(value) - set(default)
        if unknown:
            raise ConfigError(f"{name}: unknown entries {sorted(unknown)}; known: {', '.join(default)}")
        for k, v in value.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0:
                raise ConfigError(f"{name}.{k}: expected a number of at least 0, not {v!r}")
        value = {**default, **{k: float(v) for k, v in value.items()}}
    if name in _RANGES and not isinstance(value, (list, str, dict)):
        lo, hi = _RANGES[name]
        if not lo <= value <= hi:
            raise ConfigError(f"{name} = {value} is outside {lo}..{hi}")
    if name in _CHOICES and value not in _CHOICES[name]:
        raise ConfigError(f"{name} = {value!r}: choose one of {', '.join(map(str, _CHOICES[name]))}")
    return value


def config_from_dict(raw: dict, where: str = "configuration") -> LoopConfig:
    """A validated :class:`LoopConfig` from parsed TOML."""
    cfg = LoopConfig()
    sections = {f.name: f for f in dataclasses.fields(LoopConfig)}
    for section, values in raw.items():
        if section not in sections:
            near = difflib.get_close_matches(section, sections, 1)
            hint = f" (did you mean [{near[0]}]?)" if near else ""
            raise ConfigError(f"{where}: unknown section [{section}]{hint}; known: {', '.join(sections)}")
        if not isinstance(values, dict):
            raise ConfigError(f"{where}: [{section}] must be a table")
        target = getattr(cfg, section)
        known = {f.name for f in dataclasses.fields(target)}
        for key, value in values.items():
            if key not in known:
                near = difflib.get_close_matches(key, known, 1, 0.5)
                hint = f" (did you mean {near[0]}?)" if near else ""
                raise ConfigError(f"{where}: unknown key {section}.{key}{hint}")
            setattr(target, key, _check(section, key, value, getattr(target, key)))
    _cross_checks(cfg, where)
    return cfg


def _cross_checks(cfg: LoopConfig, where: str) -> None:
    from ..localization.suite import ALL_METHODS

    unknown = [m for m in cfg.vision.methods if m not in ALL_METHODS]
    if unknown:
        raise ConfigError(f"{where}: vision.methods: unknown {unknown}; known: {', '.join(ALL_METHODS)}")
    for m in (cfg.vision.fuse, *cfg.vision.fuse_fallback):
        if m and m not in cfg.vision.methods:
            cfg.vision.methods.append(m)
    unknown = [m for m in cfg.vision.fuse_fallback if m not in ("landmarks", "edge", "place", "geometric", "edge_cnn")]
    if unknown or "edge_compass" in cfg.vision.fuse_fallback:
        raise ConfigError(f"{where}: vision.fuse_fallback: {unknown or ['edge_compass']} cannot be fused (landmarks, "
                          "edge, place, geometric, edge_cnn)")
    if cfg.vision.fuse == "edge_compass":
        raise ConfigError(f"{where}: vision.fuse = edge_compass would count the compass twice; fuse edge")
    if cfg.vision.fuse not in ("landmarks", "edge", "place", "geometric", "edge_cnn"):
        raise ConfigError(f"{where}: vision.fuse = {cfg.vision.fuse!r}: fuse an edge method that states its "
                          "uncertainty (landmarks, edge, place, geometric, edge_cnn)")
    if cfg.filter.history_s < cfg.gps.latency_s + 1.0:
        raise ConfigError(f"{where}: filter.history_s = {cfg.filter.history_s} would drop every GPS fix: an epoch "
                          f"completes up to a second after its time, so it must be at least gps.latency_s + 1.0")
    h = cfg.health
    if h.hdop_suspect > h.hdop_degraded or h.suspect_satellites < h.min_satellites:
        raise ConfigError(f"{where}: health: the suspect limits must lie before the degraded ones")
    for spec in cfg.output.nmea:
        kind, _, rest = spec.partition(":")
        if kind not in ("pty", "serial", "tcp", "file") or not rest:
            raise ConfigError(f"{where}: output.nmea {spec!r}: expected pty:PATH, serial:DEVICE@BAUD, tcp:PORT "
                              f"or file:PATH")
        if kind == "tcp" and not rest.isdigit():
            raise ConfigError(f"{where}: output.nmea {spec!r}: a TCP port is a number")
        if kind == "serial" and "@" in rest and not rest.rsplit("@", 1)[1].isdigit():
            raise ConfigError(f"{where}: output.nmea {spec!r}: the baud after @ is a number")


def load_config(path: str | Path) -> LoopConfig:
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such configuration file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    return config_from_dict(raw, str(path))


def check_devices(cfg: LoopConfig) -> list[str]:
    """What the service needs and cannot find (for ``edge run``: missing devices are an error
    at start, not a silent retry)."""
    problems = []
    src = cfg.camera.source
    if not src:
        problems.append("camera.source is not set")
    elif not src.startswith("gst:") and not Path(src).exists():
        problems.append(f"camera.source {src}: no such device or file")
    if not cfg.gps.port:
        problems.append("gps.port is not set")
    elif not Path(cfg.gps.port).exists():
        problems.append(f"gps.port {cfg.gps.port}: no such device")
    if cfg.compass.bus != "emulated":
        if not cfg.compass.bus.isdigit():
            problems.append(f"compass.bus {cfg.compass.bus!r}: an I2C bus number or \"emulated\"")
        elif not Path(f"/dev/i2c-{cfg.compass.bus}").exists():
            problems.append(f"compass.bus {cfg.compass.bus}: no /dev/i2c-{cfg.compass.bus}")
    if cfg.compass.calibration and not Path(cfg.compass.calibration).is_file():
        problems.append(f"compass.calibration {cfg.compass.calibration}: no such file")
    if not Path(cfg.vision.models).is_dir():
        problems.append(f"vision.models {cfg.vision.models}: no such folder")
    if cfg.vision.map:
        from ..map.folder import MapError, MapFolder
        try:
            MapFolder.load(cfg.vision.map)
        except MapError as exc:
            problems.append(f"vision.map: {exc}")
    if not cfg.output.nmea and not cfg.output.mcap:
        problems.append("output: neither output.nmea nor output.mcap is set: the service would publish nothing")
    return problems
