"""Sensor profiles for the simulator: which receiver and which compass mounting a drive has.

A profile is a TOML file. ``[gps]`` describes the receiver, ``[compass]`` the magnetometer and the
platform it rides on. A key left out keeps its default, and the defaults are the simulator's
long-standing models: the paper's BU-353-S4 class receiver and a level HMC5883L at 75 Hz.
An unknown key is an error that names the nearest known one. The shipped profiles are in
``sim/profiles/``; ``edge simulate session --gps-profile NAME|FILE --compass-profile NAME|FILE``
takes either a shipped name or a path.

Units are in the key names: metres, seconds, hertz, degrees, microtesla. Pairs are
``[min, max]``, drawn uniformly per span.

GPS (``[gps]``):
- ``bias_sigma_m``, ``bias_tau_s``: the wandering bias per horizontal axis, as a first-order
  Gauss-Markov process (one sigma, m; correlation time, s). Vertical: twice the sigma.
- ``white_sigma_m``: white noise per horizontal axis, per epoch (m).
- ``rate_hz``: epochs per second. ``latency_s``: from an epoch's time of validity to its first
  byte on the line. ``baud``: the line rate; the epoch's sentences must fit in one period.
- ``multipath_per_min``: multipath spans per minute on an urban-canyon drive.
  ``multipath_jump_m``: the jump of a span, ``[min, max]``. ``multipath_hold_s``: how long it is
  held. ``multipath_revealed_fraction``: the share of spans that the receiver's HDOP and
  satellite count show (the rest are hidden: the hard case).
- ``outage_per_min``, ``outage_s``: outages per minute on an outage drive, and their lengths.
- ``sends_gst``: the receiver sends GST, its own error estimate. The estimate is honest in open
  sky and during revealed multipath, but not during hidden multipath.
- ``hdop``: the open-sky HDOP centre. ``satellites``: the open-sky count, ``[min, max]``.
  ``quality``: the GGA fix quality (1 GPS, 2 DGPS, 4 RTK fixed).

Compass (``[compass]``):
- ``noise_deg``: per-sample heading noise of a level, calibrated chip (deg, one sigma).
- ``tilt_sigma_deg``, ``tilt_tau_s``: roll and pitch of the platform, each a Gauss-Markov process
  (one sigma, deg; correlation time, s). Kerbs and cross-slopes tilt a wheelchair by a few
  degrees. The chip is not level then, so a heading taken as level errs by about
  tan(inclination) x tilt: 1.15 deg per deg at Koganei (49 deg inclination).
- ``motor_field_uT``: a field fixed in the robot's frame, proportional to the commanded speed
  (full at 1.5 m/s). This is the motors' current, which no calibration at rest sees.
- ``hard_iron_drift_uT_per_h``: the hard-iron offset drifts in a fixed random direction at this rate.
- ``rate_hz``: the chip's output rate; one of the HMC5883L's rates.
- ``accelerometer``: an MPU-6050 rides beside the compass (recorded at 100 Hz on ``/imu/accel``):
  it feels the same roll and pitch, the platform's own acceleration (the speed's change and the
  centripetal v x yaw rate) and white noise of ``accel_noise_mg`` (milli-g per axis).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:         # Python 3.10
    import tomli as tomllib

from firmware_bridge.compass.hmc5883l import RATES_HZ as HMC_RATES_HZ

PROFILE_DIR = Path(__file__).with_name("profiles")
MULTIPATH_MEAN_HOLD_S = 32.5        # the defaults' mean span, with a mean gap of 37.5 s: one per 70 s
OUTAGE_GAP_S = (30.0, 120.0)        # the defaults' gap between outages


@dataclass(frozen=True)
class GpsProfile:
    """A receiver class (ENU metres, seconds)."""

    receiver: str = "simulated SiRF IV (BU-353-S4 class)"
    bias_sigma_m: float = 3.6
    bias_tau_s: float = 60.0
    white_sigma_m: float = 1.5
    rate_hz: float = 1.0
    latency_s: float = 0.05
    baud: int = 4800
    multipath_per_min: float = 60.0 / 70.0
    multipath_jump_m: tuple[float, float] = (10.0, 60.0)
    multipath_hold_s: tuple[float, float] = (5.0, 60.0)
    multipath_revealed_fraction: float = 0.5
    outage_per_min: float = 60.0 / 235.0
    outage_s: tuple[float, float] = (20.0, 300.0)
    sends_gst: bool = False
    hdop: float = 0.95
    satellites: tuple[int, int] = (8, 11)
    quality: int = 1
    name: str = "default"

    def multipath_gap_scale(self) -> float:
        """The factor on the defaults' gap between multipath spans (uniform 15-60 s) that gives
        ``multipath_per_min``."""
        hold = 0.5 * (self.multipath_hold_s[0] + self.multipath_hold_s[1])
        return (60.0 / self.multipath_per_min - hold) / 37.5

    def outage_gap_scale(self) -> float:
        """The factor on the defaults' gap between outages (uniform 30-120 s) that gives ``outage_per_min``."""
        length = 0.5 * (self.outage_s[0] + self.outage_s[1])
        return (60.0 / self.outage_per_min - length) / (0.5 * sum(OUTAGE_GAP_S))

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class CompassProfile:
    """A magnetometer and the platform it rides on (degrees, microtesla, seconds)."""

    noise_deg: float = math.degrees(0.0015 / (0.46 * math.cos(math.radians(49.0))))   # 0.0015 G per axis
    tilt_sigma_deg: float = 0.0
    tilt_tau_s: float = 2.0
    motor_field_uT: float = 0.0
    hard_iron_drift_uT_per_h: float = 0.0
    rate_hz: float = 75.0
    accelerometer: bool = False
    accel_noise_mg: float = 3.0
    mounting: str = "level, clear of the motors"
    name: str = "default"

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


RTK = GpsProfile(receiver="simulated RTK-fixed survey receiver", bias_sigma_m=0.01, white_sigma_m=0.015,
                 hdop=0.6, quality=4, name="rtk")
"""The survey receiver of ``--gps-grade rtk``: centimetres."""

_RANGES = {
    "bias_sigma_m": (0.0, 100.0), "bias_tau_s": (1.0, 3600.0), "white_sigma_m": (0.0, 100.0),
    "rate_hz": (0.1, 20.0), "latency_s": (0.0, 1.0), "baud": (1200, 921600), "multipath_per_min": (0.0, 30.0),
    "multipath_jump_m": (0.0, 500.0), "multipath_hold_s": (0.5, 600.0), "multipath_revealed_fraction": (0.0, 1.0),
    "outage_per_min": (0.0, 30.0), "outage_s": (0.5, 3600.0), "hdop": (0.5, 20.0), "satellites": (4, 40),
    "quality": (1, 5), "noise_deg": (0.0, 30.0), "tilt_sigma_deg": (0.0, 30.0), "tilt_tau_s": (0.05, 600.0),
    "motor_field_uT": (0.0, 100.0), "hard_iron_drift_uT_per_h": (0.0, 100.0), "rate_hz_compass": (0.75, 75.0),
    "accel_noise_mg": (0.0, 100.0),
}


class ProfileError(ValueError):
    """A profile that the simulator refuses, with the file, the key and the reason."""


def _value(where: str, key: str, value, default):
    lo, hi = _RANGES.get(key, (None, None))
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ProfileError(f"{where}: {key}: expected true or false, not {value!r}")
        return value
    if isinstance(default, str):
        if not isinstance(value, str) or any(c in value for c in "\0\n\r"):
            raise ProfileError(f"{where}: {key}: expected a one-line string, not {value!r}")
        return value
    if isinstance(default, tuple):
        if not (isinstance(value, list) and len(value) == 2):
            raise ProfileError(f"{where}: {key}: expected a [min, max] pair, not {value!r}")
        pair = tuple(_value(where, key, v, default[0]) for v in value)
        if pair[0] > pair[1]:
            raise ProfileError(f"{where}: {key} = {list(value)}: min above max")
        return pair
    kind = int if isinstance(default, int) else float
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (kind is int and not isinstance(value, int)):
        raise ProfileError(f"{where}: {key}: expected {'a whole number' if kind is int else 'a number'}, "
                           f"not {value!r}; units go in the key's name")
    value = kind(value)
    if not math.isfinite(value) or (lo is not None and not lo <= value <= hi):
        raise ProfileError(f"{where}: {key} = {value!r} is outside {lo:g}..{hi:g}")
    return value


def _section(where: str, cls, raw: dict, name: str):
    known = {f.name: f.default for f in dataclasses.fields(cls) if f.name != "name"}
    values = {}
    for key, value in raw.items():
        if key not in known:
            near = difflib.get_close_matches(key, known, 1, 0.5)
            hint = f" (did you mean {near[0]}?)" if near else ""
            raise ProfileError(f"{where}: unknown key {key}{hint}; known: {', '.join(known)}")
        range_key = "rate_hz_compass" if cls is CompassProfile and key == "rate_hz" else key
        values[key] = _value(where, range_key if range_key in _RANGES else key, value, known[key])
    return cls(**values, name=name)


def _check_gps(where: str, p: GpsProfile) -> None:
    if p.multipath_per_min > 0 and p.multipath_gap_scale() < 0:
        raise ProfileError(f"{where}: multipath_per_min = {p.multipath_per_min:g} with spans of "
                           f"{p.multipath_hold_s[0]:g}-{p.multipath_hold_s[1]:g} s leaves no time between them")
    if p.outage_per_min > 0 and p.outage_gap_scale() < 0:
        raise ProfileError(f"{where}: outage_per_min = {p.outage_per_min:g} with outages of "
                           f"{p.outage_s[0]:g}-{p.outage_s[1]:g} s leaves no time between them")


def _check_compass(where: str, p: CompassProfile) -> None:
    if p.rate_hz not in HMC_RATES_HZ:
        raise ProfileError(f"{where}: rate_hz = {p.rate_hz:g}: the HMC5883L runs at "
                           f"{', '.join(f'{r:g}' for r in HMC_RATES_HZ)} Hz")


def _resolve(spec: str | Path) -> Path:
    path = Path(spec)
    if path.suffix != ".toml" and not path.exists():
        path = PROFILE_DIR / f"{spec}.toml"
    if not path.is_file():
        shipped = ", ".join(shipped_profiles()) or "none"
        raise ProfileError(f"{spec}: no such profile file (shipped: {shipped})")
    return path


def _load(spec: str | Path, section: str) -> tuple[str, dict]:
    path = _resolve(spec)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ProfileError(f"{path}: cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{path}: not TOML: {exc}") from None
    other = [k for k in raw if k != section]
    if other:
        raise ProfileError(f"{path}: unexpected [{'], ['.join(other)}]: a {section} profile has [{section}] only")
    if not isinstance(raw.get(section, {}), dict):
        raise ProfileError(f"{path}: [{section}] must be a table")
    return str(path), raw.get(section, {})


def load_gps_profile(spec: str | Path) -> GpsProfile:
    """The receiver of a shipped profile's name or a TOML file's ``[gps]`` table."""
    where, raw = _load(spec, "gps")
    profile = _section(where, GpsProfile, raw, Path(where).stem)
    _check_gps(where, profile)
    return profile


def load_compass_profile(spec: str | Path) -> CompassProfile:
    """The compass of a shipped profile's name or a TOML file's ``[compass]`` table."""
    where, raw = _load(spec, "compass")
    profile = _section(where, CompassProfile, raw, Path(where).stem)
    _check_compass(where, profile)
    return profile


def shipped_profiles() -> dict[str, str]:
    """{name: section} of the profiles in ``sim/profiles/``."""
    return {path.stem: next(iter(tomllib.loads(path.read_text(encoding="utf-8"))), "")
            for path in sorted(PROFILE_DIR.glob("*.toml"))}
