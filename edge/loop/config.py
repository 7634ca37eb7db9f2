"""The loop's configuration: one TOML file, validated at start with clear errors.

Every key names its unit (``_ms``, ``_s``, ``_hz``, ``_m``, ``_deg``); a key the loop does not
know is an error that suggests the nearest known one (a ``budget_s`` where ``budget_ms`` is
meant is caught, not silently ignored). ``edge replay`` uses the same settings, with the
sources taken from the session instead of devices. Sections and defaults are the dataclasses
below; ``systemd/edge.toml`` is a complete example.

Loading checks what needs no file or device: types, :data:`RANGES` (every number, finite),
:data:`CHOICES`, the output specs (:mod:`.sinkspec`), each serial output's line budget, and the
settings that must agree. :func:`check_devices` (:mod:`.preflight`) checks what start needs of the
machine; ``edge run`` runs both at every start and for ``--check``, which also probes.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:         # Python 3.10
    import tomli as tomllib

from firmware_bridge.compass.hmc5883l import ADDRESS as HMC_ADDRESS
from firmware_bridge.compass.hmc5883l import RATES_HZ as HMC_RATES_HZ
from firmware_bridge.compass.qmc5883l import ADDRESS as QMC_ADDRESS
from firmware_bridge.compass.qmc5883l import RATES_HZ as QMC_RATES_HZ
from firmware_bridge.compass.emulator.faults import parse_fault
from firmware_bridge.imu.mpu6050 import ADDRESS as IMU_ADDRESS
from firmware_bridge.imu.mpu6050 import rate_divider
from firmware_bridge.nmea.encode import DEFAULT_SENTENCES, validate_sentence_set
from firmware_bridge.nmea_out.budget import check_config

from ..compass.learning import tilt_heading_sigma_deg
from ..compass.mounting import parse_orientation
from ..fusion.compass_health import CompassHealthConfig
from ..fusion.ekf import SENSORS, FilterConfig
from ..fusion.gps_health import HealthConfig
from .sinkspec import SERIAL_BAUDS, SinkSpecError, parse_sink_spec


RECEIVER_DIR = Path(__file__).with_name("receivers")
PRESET_SECTIONS = ("gps", "filter", "health")


class ConfigError(ValueError):
    """A configuration that the loop refuses, with the key and the reason."""


@dataclass
class CameraConfig:
    source: str = ""            # /dev/videoN, a video file, or "gst:<GStreamer pipeline>"
    rate_hz: float = 10.0       # frames per second asked of the device; a file plays at this rate
    loop_file: bool = False     # a video file starts over at its end (bench and tests)
    stale_s: float = 2.0        # no frame for this long: the loop's camera state is stale
    forward_m: float = 0.0      # where the camera sits from the point edge reports (the GPS antenna):
    left_m: float = 0.0         # metres ahead and to the left (edge/lever_arm.py); a session's own wins
    height_m: float = 0.0       # the camera's centre above the ground (visual odometry's scale); 0: not
                                # known, no visual odometry; a session's own (camera_height_m) wins
    pitch_deg: float = 0.0      # the camera's tilt up from level (negative: looking down at the ground)


@dataclass
class GpsConfig:
    receiver: str = "bu353s4"   # the receiver preset (edge/loop/receivers/NAME.toml) that sets the GPS noise,
                                # the filter's bias model and the monitor's alarm rate; keys given here win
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
    max_age_s: float = 1.0      # a fix or GGA delivered this long after it was read is dropped (counted),
                                # never fused late; 0: never dropped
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
    sigma_deg: float = 2.0      # one sigma of a calibrated heading on a level platform
    tilt_sigma_deg: float = 0.0     # the platform's roll and pitch (one sigma each) without an accelerometer:
                                # adds tan(inclination_deg) x this to the heading's sigma (docs/profiles.md)
    inclination_deg: float = 49.0   # the field's dip here (deg; 49 at Tokyo; the WMM gives yours)
    learn: bool = True          # learn the heading errors of motors and stale hard iron against GPS course
                                # while driving straight on trusted GPS, and take them off (edge/compass/learning.py)
    learn_from_vision: bool = True      # ... and against the heading of verified vision fixes (a map's PnP),
                                # at any speed, where they are sure of it (learn_vision_sigma_deg)
    learn_vision_sigma_deg: float = 1.5
    update_hz: float = 10.0     # averaged readings enter the filter at this rate
    emulated_heading_deg: float = 90.0  # bus "emulated": the magnetic heading the emulated chip sees
    emulated_fault: str = ""    # bus "emulated": a register fault, KIND@T0[-T1] (seconds after start; freeze,
                                # stop, nack, counts:x=V,...), for fault-injection runs

    @property
    def heading_sigma_deg(self) -> float:
        """One sigma of a heading update (deg): the level chip's, and the tilt budget's."""
        return math.hypot(self.sigma_deg, tilt_heading_sigma_deg(self.tilt_sigma_deg, self.inclination_deg))


@dataclass
class ImuConfig:
    chip: str = ""              # the accelerometer beside the compass, for tilt compensation: "" (none)
                                # or mpu6050 (MPU-6500/9250/9255 answer alike)
    bus: str = "1"              # the I2C bus number (/dev/i2c-N), or "emulated" (a level chip at rest)
    address: int = 0            # 0: the chip's default (0x68; 0x69 with AD0 high)
    rate_hz: float = 100.0      # the output rate: 1000 / (1 + n) Hz
    range_g: float = 2.0        # +-2, 4, 8 or 16 g
    orientation: str = "x=forward,y=left,z=up"   # where the chip's axes point on the robot (as the compass's)
    tilt_residual_deg: float = 0.5   # one sigma of the roll and pitch it gives (the motion taken off):
                                # replaces compass.tilt_sigma_deg in a compensated heading's sigma

    @property
    def fitted(self) -> bool:
        return bool(self.chip)


# each vision stage's latency on the reference machine (2 cores, int8 models; the medians of
# `edge replay --latency measured` on the urban-canyon drive, seed 42), for modelled replay
DEFAULT_STAGE_LATENCY_MS = {"decode": 1.0, "detector": 11.0, "edge_cnn": 1.7, "place": 34.0, "geometric": 2.0,
                            "paper": 60.0, "structure": 40.0}


@dataclass
class VisionConfig:
    models: str = "models"
    map: str = "maps/sim-street"   # a map folder (edge map build): the shipped one is the simulated street
                                # (scripts/build_street_map.py); empty: the models' own street (docs/maps.md)
    on_map: str = "structure"   # a map that holds structure: "structure" localizes against its 3D points alone
                                # (methods, fuse and fuse_fallback set so; see VisionConfig.for_map);
                                # "configured": the methods below. Giving methods, fuse or fuse_fallback
                                # in the file (or edge replay --methods / --fuse) means "configured"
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
    map_offsets: bool = True    # a fix against a map model that states its placement: that placement is
                                # the model's offset in the filter, shared by its fixes (false: white
                                # noise of every fix, as before 2026-12-24; docs/maps.md)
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

    def for_map(self, holds_structure: bool) -> str | None:
        """Set the methods for a map (``on_map``): where it holds structure, its 2D-3D matches and
        PnP alone, fused with no fallback (on the simulated maps the only vision with no
        wrong-place fix fused, and the fastest: docs/maps.md); else nothing changes. Returns
        what it did, in words, or None."""
        if not holds_structure or self.on_map != "structure":
            return None
        self.methods, self.fuse, self.fuse_fallback = ["structure"], "structure", []
        return "the map holds structure: vision localizes against its 3D points alone (vision.on_map)"

    @property
    def fuse_order(self) -> tuple[str, ...]:
        """The methods whose estimate may enter the filter, the first that gives one (``fuse``,
        then ``fuse_fallback``)."""
        return (self.fuse, *self.fuse_fallback)


@dataclass
class OdometryConfig:
    """Visual odometry on the ground plane (:mod:`edge.odometry`): the robot's speed between
    camera frames, fused as a speed measurement (it keeps the dead reckoning moving through GPS
    outages and vision gaps). Needs ``camera.height_m``."""

    enabled: bool = True
    max_features: int = 200     # ground corners tracked per frame pair
    min_points: int = 30        # a step needs this many tracks that the ground plane explains
    max_gap_s: float = 0.5      # frames farther apart than this are not paired
    max_rms_px: float = 2.0     # a fit whose robust residual scale exceeds this is refused
    max_speed_mps: float = 2.0  # the fastest the robot drives: how far a slow camera's tracks are seeded
    sigma_scale: float = 3.0    # the fit's own speed sigma times this ...
    sigma_floor_mps: float = 0.05   # ... and this, in quadrature: the stated sigma (the fit's own is
                                # 4x too small on simulated drives: the platform's pitch jitter)


@dataclass
class OutputConfig:
    nmea: list[str] = field(default_factory=list)   # "pty:PATH", "serial:DEVICE@BAUD", "tcp:PORT", "file:PATH"
    rate_hz: float = 5.0
    talker: str = "GN"
    sentences: list[str] = field(default_factory=lambda: list(DEFAULT_SENTENCES))   # GST with HDT breaks
                                # gpsd 3.22's JSON (docs/autopilot.md): GST is opt-in
    vision_quality: int = 1     # GGA quality of a fix without GPS: 1 for ArduPilot, 6 for dead-reckoning-aware consumers
    vision_satellites: int = 6  # GGA satellites of such a fix (ArduPilot and gpsd want at least 4)
    max_sigma_m: float = 30.0   # a fused sigma above this is sent as no fix
    mcap: str = ""              # an output session (fused fix, detections, health)


@dataclass
class LoopConfig:
    camera: CameraConfig = field(default_factory=CameraConfig)
    gps: GpsConfig = field(default_factory=GpsConfig)
    compass: CompassConfig = field(default_factory=CompassConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    vision: VisionConfig = field(default_factory=VisionConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    health: HealthConfig = field(default_factory=HealthConfig)            # the GPS monitor
    compass_health: CompassHealthConfig = field(default_factory=CompassHealthConfig)
    output: OutputConfig = field(default_factory=OutputConfig)

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


# Every numeric key's allowed values, inclusive (floats must also be finite): the one table that
# the loader enforces, docs/loop.md lists and the fuzzer (edge_tools/faults/config.py) checks
# loaded configurations against. ``vision.latency_ms.*``: each entry of that table.
RANGES = {
    "camera.rate_hz": (1, 60), "camera.stale_s": (0.1, 60), "camera.forward_m": (-10, 10), "camera.left_m": (-10, 10),
    "camera.height_m": (0.0, 20.0), "camera.pitch_deg": (-60, 30),
    "odometry.max_features": (20, 2000), "odometry.min_points": (6, 2000), "odometry.max_gap_s": (0.02, 5.0),
    "odometry.max_rms_px": (0.1, 20), "odometry.max_speed_mps": (0.1, 30), "odometry.sigma_scale": (1.0, 100),
    "odometry.sigma_floor_mps": (0.0, 10),
    "gps.latency_s": (0.0, 2.0), "gps.uere_m": (0.5, 50), "gps.white_fraction": (0.05, 1.0),
    "gps.white_floor_m": (0.0, 20), "gps.min_speed_mps": (0, 10), "gps.speed_sigma_mps": (0.01, 10),
    "gps.course_sigma_deg": (0.1, 90), "gps.plane_far_m": (1000.0, 2.1e7), "gps.max_age_s": (0.0, 10.0),
    "compass.address": (0, 0x77), "compass.rate_hz": (0.75, 200), "compass.declination_deg": (-60, 60),
    "imu.address": (0, 0x77), "imu.rate_hz": (3.9, 1000), "imu.range_g": (2, 16), "imu.tilt_residual_deg": (0.0, 20),
    "compass.sigma_deg": (0.1, 45), "compass.tilt_sigma_deg": (0.0, 20), "compass.learn_vision_sigma_deg": (0.1, 10), "compass.inclination_deg": (-89, 89), "compass.update_hz": (0.5, 50), "compass.emulated_heading_deg": (-360, 360),
    "vision.min_support": (0, 10000), "vision.init_min_support": (0, 10000), "vision.threads": (1, 64),
    "vision.budget_ms": (10, 2000), "vision.max_rate_hz": (0.1, 30), "vision.max_sigma_m": (0.5, 100),
    "vision.sigma_scale": (0.5, 10), "vision.min_sigma_m": (0.0, 20), "vision.prior_sigma_floor_m": (0.5, 50),
    "vision.unverified_sigma_floor_m": (0, 100), "vision.unverified_below_sigma_m": (0, 100),
    "vision.reset_after": (1, 100), "vision.reset_window_s": (1, 120), "vision.latency_ms.*": (0, 10000),
    "filter.accel_sigma_mps2": (0.01, 20), "filter.yaw_accel_sigma_radps2": (0.001, 10),
    "filter.history_s": (0.0, 10.0), "filter.initial_sigma_m": (0.1, 1e5),
    "filter.initial_heading_sigma_deg": (1, 360), "filter.gps_bias_sigma_m": (0.1, 100),
    "filter.gps_bias_tau_s": (1, 3600), "filter.compass_bias_sigma_deg": (0.1, 30),
    "filter.compass_bias_tau_s": (1, 36000), "filter.map_offset_walk_m": (0.0, 10.0),
    **{f"filter.gate_{s}": (0.5, 0.999999) for s in SENSORS},
    "health.timeout_s": (0.5, 60), "health.min_satellites": (0, 99), "health.suspect_satellites": (0, 99),
    "health.hdop_degraded": (0.5, 99.99), "health.hdop_suspect": (0.5, 99.99),
    "health.sigma_degraded_m": (0.1, 1000), "health.sigma_suspect_m": (0.1, 1000),
    "health.nis_probability": (0.9, 0.999999), "health.vision_disagree_sigma": (1, 100),
    "health.recover_s": (0, 120), "health.reanchor_s": (1, 600), "health.reanchor_measured_s": (1, 3600),
    "health.nis_adapt_tau_s": (0, 3600), "health.nis_scale_max": (1, 20),
    "compass_health.field_tolerance": (0.01, 0.9), "compass_health.gate_window": (1, 100),
    "compass_health.gate_fail_disturbed": (1, 100), "compass_health.recover_s": (0, 120),
    "compass_health.reference_samples": (1, 10000), "compass_health.stale_s": (0.05, 60),
    "compass_health.frozen_samples": (2, 100000),
    "output.rate_hz": (1, 10), "output.vision_satellites": (0, 99), "output.max_sigma_m": (1, 1000),
}
CHOICES = {
    "vision.precision": ("int8", "fp32"), "compass.chip": ("hmc5883l", "qmc5883l"),
    "imu.chip": ("", "mpu6050"), "imu.range_g": (2.0, 4.0, 8.0, 16.0), "output.talker": ("GP", "GN"),
    "output.vision_quality": (1, 6), "vision.latency": ("modelled", "measured"), "gps.baud": (0, *SERIAL_BAUDS),
    "vision.on_map": ("structure", "configured"),
}
# gps.receiver: the names of the shipped presets (receiver_names()), checked when it is loaded
CHIP_RATES_HZ = {"hmc5883l": HMC_RATES_HZ, "qmc5883l": QMC_RATES_HZ}
CHIP_ADDRESSES = {"hmc5883l": HMC_ADDRESS, "qmc5883l": QMC_ADDRESS}
VISION_CHOICE_KEYS = ("methods", "fuse", "fuse_fallback")   # any of these given: vision.on_map = "configured"
FUSABLE = ("landmarks", "edge", "place", "geometric", "edge_cnn", "structure")   # methods that state their uncertainty


def range_of(name: str) -> tuple[float, float] | None:
    """The allowed (low, high) of a dotted key (``vision.latency_ms.detector`` too), or None."""
    if name in RANGES:
        return RANGES[name]
    head, _, _ = name.rpartition(".")
    return RANGES.get(f"{head}.*")


def _show(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else f"{text[:20]}...({len(text)} characters)"


def _in_range(name: str, value) -> None:
    bounds = range_of(name)
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{name} = {value}: not a finite number")
    if bounds is not None and not bounds[0] <= value <= bounds[1]:
        raise ConfigError(f"{name} = {_show(value)} is outside {bounds[0]:g}..{bounds[1]:g}")


def _text(name: str, value: str) -> str:
    if any(c in value for c in "\0\n\r"):
        raise ConfigError(f"{name}: {value!r} holds a control character (NUL or a line break)")
    return value


def _number(name: str, value, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{name}: expected a number (in {unit}), not {value!r}; units go in the key's name")
    try:
        return float(value)
    except OverflowError:
        raise ConfigError(f"{name} = {_show(value)}: not a finite number") from None


def _check(section: str, key: str, value, default) -> object:
    name = f"{section}.{key}"
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{name}: expected true or false, not {value!r}")
    elif isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name}: expected a whole number, not {value!r}")
    elif isinstance(default, float):
        value = _number(name, value, key.rsplit("_", 1)[-1])
    elif isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{name}: expected a string, not {value!r}")
        _text(name, value)
    elif isinstance(default, list):
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{name}: expected a list of strings, not {value!r}")
        value = [_text(name, v) for v in value]
    elif isinstance(default, dict):
        if not isinstance(value, dict):
            raise ConfigError(f"{name}: expected a table, not {value!r}")
        unknown = set(value) - set(default)
        if unknown:
            raise ConfigError(f"{name}: unknown entries {sorted(unknown)}; known: {', '.join(default)}")
        for k, v in value.items():
            v = _number(f"{name}.{k}", v, key.rsplit("_", 1)[-1])
            _in_range(f"{name}.{k}", v)
        value = {**default, **{k: float(v) for k, v in value.items()}}
    if not isinstance(value, (list, str, dict, bool)):
        _in_range(name, value)
    if name in CHOICES and value not in CHOICES[name]:
        raise ConfigError(f"{name} = {value!r}: choose one of {', '.join(map(str, CHOICES[name]))}")
    return value


def config_from_dict(raw: dict, where: str = "configuration", receiver: str | None = None) -> LoopConfig:
    """A validated :class:`LoopConfig` from parsed TOML: the checks that need no file or
    device (those are :func:`check_devices`'s). The receiver preset (``receiver``, else
    ``gps.receiver``, else bu353s4) is applied first; the keys that ``raw`` gives win."""
    cfg = LoopConfig()
    name = receiver
    if name is None:
        gps = raw.get("gps")
        name = gps.get("receiver", cfg.gps.receiver) if isinstance(gps, dict) else cfg.gps.receiver
        if not isinstance(name, str):
            raise ConfigError(f"{where}: gps.receiver: expected a preset's name ({', '.join(receiver_names())}), "
                              f"not {name!r}")
    _apply(cfg, load_receiver(name), f"receiver preset {name}")
    _apply(cfg, raw, where)
    v = raw.get("vision")
    if isinstance(v, dict) and "on_map" not in v and any(k in v for k in VISION_CHOICE_KEYS):
        cfg.vision.on_map = "configured"          # the file chose its methods: they hold on a map too
    cfg.gps.receiver = name
    _cross_checks(cfg, where)
    return cfg


def _apply(cfg: LoopConfig, raw: dict, where: str) -> None:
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
            try:
                setattr(target, key, _check(section, key, value, getattr(target, key)))
            except ConfigError as exc:
                raise ConfigError(f"{where}: {exc}") from None
    return cfg


def recheck(cfg: LoopConfig, where: str) -> None:
    """The cross-checks again, after a command line changed a loaded configuration."""
    _cross_checks(cfg, where)


def _cross_checks(cfg: LoopConfig, where: str) -> None:
    """Settings that are each valid but not together; each message names its keys."""
    from ..localization.suite import ALL_METHODS

    def refuse(message: str):
        raise ConfigError(f"{where}: {message}")

    v = cfg.vision
    unknown = [m for m in v.methods if m not in ALL_METHODS]
    if unknown:
        refuse(f"vision.methods: unknown {unknown}; known: {', '.join(ALL_METHODS)}")
    if v.fuse == "edge_compass":
        refuse("vision.fuse = edge_compass would count the compass twice; fuse edge")
    if v.fuse not in FUSABLE:
        refuse(f"vision.fuse = {v.fuse!r}: fuse an edge method that states its uncertainty ({', '.join(FUSABLE)})")
    unknown = [m for m in v.fuse_fallback if m not in FUSABLE]
    if unknown:
        refuse(f"vision.fuse_fallback: {unknown} cannot be fused ({', '.join(FUSABLE)})")
    for m in v.fuse_order:
        if m not in v.methods:
            v.methods.append(m)
    if not v.models.strip():
        refuse("vision.models is empty: name the models folder")
    if v.init_min_support < v.min_support:
        refuse(f"vision.init_min_support = {v.init_min_support} is below vision.min_support = {v.min_support}: "
               "placing a filter needs at least the support of a fused fix")
    if v.min_sigma_m > v.max_sigma_m:
        refuse(f"vision.min_sigma_m = {v.min_sigma_m} is above vision.max_sigma_m = {v.max_sigma_m}: every fix "
               "would be refused")
    if cfg.filter.history_s < cfg.gps.latency_s + 1.0:
        refuse(f"filter.history_s = {cfg.filter.history_s} would drop every GPS fix: an epoch completes up to a "
               f"second after its time, so it must be at least gps.latency_s + 1.0")
    h = cfg.health
    if h.hdop_suspect > h.hdop_degraded or h.suspect_satellites < h.min_satellites \
            or h.sigma_suspect_m > h.sigma_degraded_m:
        refuse("health: the suspect limits must lie before the degraded ones (hdop_suspect <= hdop_degraded, "
               "suspect_satellites >= min_satellites, sigma_suspect_m <= sigma_degraded_m)")
    ch = cfg.compass_health
    if ch.gate_fail_disturbed > ch.gate_window:
        refuse(f"compass_health.gate_fail_disturbed = {ch.gate_fail_disturbed} is more than "
               f"compass_health.gate_window = {ch.gate_window}: the compass could never be disturbed")
    if 0.0 < cfg.gps.max_age_s < 0.5:
        refuse(f"gps.max_age_s = {cfg.gps.max_age_s:g}: an epoch closed by the quiet line is already 0.2-0.35 s "
               "old; under 0.5 s every fix would be dropped as stale (0 turns the rule off)")
    _compass_checks(cfg.compass, refuse)
    _imu_checks(cfg.imu, cfg.compass, refuse)
    _output_checks(cfg, refuse)


def _compass_checks(c: CompassConfig, refuse) -> None:
    if c.bus != "emulated" and not (c.bus.isascii() and c.bus.isdigit() and len(c.bus) <= 4):
        refuse(f"compass.bus = {c.bus!r}: an I2C bus number (/dev/i2c-N) or \"emulated\"")
    rates = CHIP_RATES_HZ[c.chip]
    if c.rate_hz not in rates:
        refuse(f"compass.rate_hz = {c.rate_hz:g}: the {c.chip} runs at {', '.join(f'{r:g}' for r in rates)} Hz")
    if c.address and not 0x03 <= c.address <= 0x77:
        refuse(f"compass.address = {c.address:#x}: a 7-bit I2C address is 0x03..0x77 (0: the chip's own)")
    own = CHIP_ADDRESSES[c.chip]
    if c.bus == "emulated" and c.address not in (0, own):
        refuse(f"compass.address = {c.address:#x}: the emulated {c.chip} answers at {own:#x} only")
    if c.emulated_fault:
        if c.bus != "emulated":
            refuse(f"compass.emulated_fault = {c.emulated_fault!r}: only with compass.bus = \"emulated\"")
        try:
            parse_fault(c.emulated_fault)
        except ValueError as exc:
            refuse(f"compass.emulated_fault: {exc}")


def _imu_checks(c: ImuConfig, compass: CompassConfig, refuse) -> None:
    if not c.fitted:
        return
    if c.bus != "emulated" and not (c.bus.isascii() and c.bus.isdigit() and len(c.bus) <= 4):
        refuse(f"imu.bus = {c.bus!r}: an I2C bus number (/dev/i2c-N) or \"emulated\"")
    try:
        rate_divider(c.rate_hz)
    except ValueError:
        refuse(f"imu.rate_hz = {c.rate_hz:g}: the {c.chip} runs at 1000 / (1 + n) Hz (100, 50, 200, ...)")
    if c.address and c.address not in (IMU_ADDRESS, IMU_ADDRESS + 1):
        refuse(f"imu.address = {c.address:#x}: the {c.chip} answers at 0x68 or 0x69 (0: 0x68)")
    try:
        parse_orientation(c.orientation)
    except ValueError as exc:
        refuse(f"imu.orientation = {c.orientation!r}: {exc}")
    if c.bus == compass.bus and c.bus != "emulated" and (c.address or IMU_ADDRESS) == (compass.address or CHIP_ADDRESSES[compass.chip]):
        refuse(f"imu.address and compass.address: both {c.address or IMU_ADDRESS:#x} on bus {c.bus}")


def _output_checks(cfg: LoopConfig, refuse) -> None:
    o = cfg.output
    try:
        validate_sentence_set(o.sentences)
    except ValueError as exc:
        refuse(f"output.sentences: {exc}")
    targets: dict[str, str] = {}
    for spec in o.nmea:
        try:
            parsed = parse_sink_spec(spec)
        except SinkSpecError as exc:
            refuse(f"output.nmea {exc}")
        key = f"tcp:{parsed.port}" if parsed.kind == "tcp" else str(Path(parsed.path))
        if key in targets:
            refuse(f"output.nmea: {spec!r} and {targets[key]!r} write to the same place")
        targets[key] = spec
        inputs = {str(Path(p)) for p in (cfg.gps.port, cfg.camera.source) if p}
        if parsed.kind != "tcp" and key in inputs:
            refuse(f"output.nmea {spec!r}: writes onto an input (gps.port or camera.source)")
        if parsed.kind in ("pty", "file") and o.mcap and key == str(Path(o.mcap)):
            refuse(f"output.nmea {spec!r}: the same file as output.mcap")
    check_line_budget(cfg, refuse)


def check_line_budget(cfg: LoopConfig, refuse) -> None:
    """Each serial output's epoch (output.sentences at their widest) must fit its line at
    output.rate_hz (:func:`firmware_bridge.nmea_out.budget.check_config`); ``refuse(message)`` raises."""
    for spec in cfg.output.nmea:
        parsed = parse_sink_spec(spec)
        if parsed.kind == "serial":
            problem = check_config(tuple(cfg.output.sentences), parsed.baud, cfg.output.rate_hz)
            if problem:
                refuse(f"output.nmea {spec!r}: {problem}")


def parse_config(text: str, where: str = "configuration", receiver: str | None = None) -> LoopConfig:
    """The validated configuration of TOML ``text`` (``where`` names it in errors); ``receiver``:
    the receiver preset, over the file's ``gps.receiver``."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{where}: not valid TOML: nested too deeply") from None
    return config_from_dict(raw, where, receiver)


def load_config(path: str | Path, receiver: str | None = None) -> LoopConfig:
    """The validated configuration of a TOML file; :class:`ConfigError` says what is wrong;
    ``receiver``: the receiver preset, over the file's ``gps.receiver``."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such configuration file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the configuration: {exc}") from None
    return parse_config(text, str(path), receiver)


def default_config(receiver: str | None = None) -> LoopConfig:
    """The shipped configuration, with the receiver preset ``receiver`` (default bu353s4)."""
    return config_from_dict({}, "the defaults", receiver)


def receiver_names() -> list[str]:
    """The shipped receiver presets (``edge/loop/receivers/*.toml``)."""
    return sorted(p.stem for p in RECEIVER_DIR.glob("*.toml"))


def load_receiver(name: str) -> dict:
    """The settings of the receiver preset ``name``: [gps], [filter] and [health] tables."""
    names = receiver_names()
    if name not in names:
        near = difflib.get_close_matches(name, names, 1, 0.5)
        hint = f" (did you mean {near[0]}?)" if near else ""
        raise ConfigError(f"gps.receiver = {name!r}: no such receiver preset{hint}; shipped: {', '.join(names)}")
    path = RECEIVER_DIR / f"{name}.toml"
    raw = tomllib.loads(path.read_text(encoding="utf-8"))
    for section, values in raw.items():
        if section not in PRESET_SECTIONS or not isinstance(values, dict) or "receiver" in values:
            raise ConfigError(f"{path}: a receiver preset sets [{'], ['.join(PRESET_SECTIONS)}] only")
    return raw


def check_devices(cfg: LoopConfig) -> list[str]:
    """What start needs of this machine and cannot find or use (files, folders, devices, the
    models and the map), one line each naming its key: ``edge run`` refuses to start on any
    (see :mod:`.preflight`)."""
    from .preflight import start_problems

    return start_problems(cfg)
