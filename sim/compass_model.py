"""The robot's magnetometer: the earth's field near Koganei, the robot's own hard- and
soft-iron distortion, noise, and local disturbances near metal.

Field: 46 uT total, 49 degrees inclination, declination -7.6 degrees (west), so that the
magnetic heading is the true heading plus 7.6 degrees. Metal objects (vending machines,
cars) add a field falling off with the cube of distance, strong enough within a metre or
two to pull the heading by several degrees. Output: gauss in the chip's axes, and raw
HMC5883L counts at its default gain (1090 LSB/gauss), clipped to -4096 as the chip does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from edge.angles import magnetic_from_true_deg
from firmware_bridge.compass.hmc5883l import COUNT_RANGE, OVERFLOW

DECLINATION_DEG = -7.6
TOTAL_GA = 0.46
INCLINATION_DEG = 49.0
HMC_LSB_PER_GAUSS = 1090.0


def magnetic_from_true(true_deg, declination_deg: float = DECLINATION_DEG):
    return magnetic_from_true_deg(true_deg, declination_deg)


@dataclass
class MetalObject:
    east_m: float
    north_m: float
    strength_ga_m3: float  # field at 1 m, gauss

    def field_at(self, east: float, north: float, up: float) -> np.ndarray:
        d = np.array([self.east_m - east, self.north_m - north, 0.9 - up])
        r = max(float(np.linalg.norm(d)), 0.3)
        return self.strength_ga_m3 / r**3 * (d / r)


@dataclass
class CompassSimulator:
    rng: np.random.Generator
    hard_iron_ga: np.ndarray = field(default_factory=lambda: np.zeros(3))
    soft_iron: np.ndarray = field(default_factory=lambda: np.eye(3))
    noise_ga: float = 0.0015
    metal: list[MetalObject] = field(default_factory=list)
    mounting: np.ndarray = field(default_factory=lambda: np.eye(3))  # chip -> robot
    declination_deg: float = DECLINATION_DEG

    @classmethod
    def typical(cls, rng: np.random.Generator, metal: list[MetalObject] = ()) -> "CompassSimulator":
        """A robot whose frame and motors distort the field as a real one's do."""
        soft = np.eye(3) + rng.uniform(-0.06, 0.06, (3, 3))
        return cls(rng, rng.uniform(-0.12, 0.12, 3), (soft + soft.T) / 2, metal=list(metal))

    def earth_field_enu(self) -> np.ndarray:
        """The earth's field in ENU (gauss): horizontal part towards magnetic north."""
        inc = math.radians(INCLINATION_DEG)
        dec = math.radians(self.declination_deg)
        h = TOTAL_GA * math.cos(inc)
        return np.array([h * math.sin(dec), h * math.cos(dec), -TOTAL_GA * math.sin(inc)])

    def disturbance_enu(self, east: float, north: float, up: float = 1.0) -> np.ndarray:
        total = np.zeros(3)
        for m in self.metal:
            total += m.field_at(east, north, up)
        return total

    def field_chip(self, heading_true_deg: float, east: float, north: float, noise: bool = True,
                   roll_deg: float = 0.0, pitch_deg: float = 0.0, robot_extra_ga=None,
                   hard_iron_extra_ga=None) -> np.ndarray:
        """What the chip measures (gauss, chip axes) at (east, north): on a level robot, or one
        rolled (right side down, deg) and pitched (nose up, deg); ``robot_extra_ga`` a field fixed
        in the robot's frame (its motors), ``hard_iron_extra_ga`` a drift of the chip's offset."""
        b = self.earth_field_enu() + self.disturbance_enu(east, north)
        psi = math.radians(heading_true_deg)
        # ENU to robot (x forward, y left, z up) for a robot facing psi from true north.
        fwd = np.array([math.sin(psi), math.cos(psi), 0.0])
        left = np.array([-math.cos(psi), math.sin(psi), 0.0])
        robot = np.array([b @ fwd, b @ left, b[2]])
        if roll_deg or pitch_deg:
            robot = tilt_matrix(roll_deg, pitch_deg).T @ robot
        if robot_extra_ga is not None:
            robot = robot + robot_extra_ga
        chip = self.mounting.T @ robot
        measured = self.soft_iron @ chip + self.hard_iron_ga
        if hard_iron_extra_ga is not None:
            measured = measured + hard_iron_extra_ga
        if noise:
            measured = measured + self.rng.normal(0.0, self.noise_ga, 3)
        return measured

    def heading_error_deg(self, heading_true_deg: float, east: float, north: float) -> float:
        """How far the local disturbance moves a perfectly calibrated compass's reading
        (deg, positive: reads more clockwise). The reading turns opposite to the field:
        a field swung 5 degrees clockwise reads 5 degrees less."""
        b0 = self.earth_field_enu()
        b = b0 + self.disturbance_enu(east, north)
        swing = math.degrees(math.atan2(b[0], b[1]) - math.atan2(b0[0], b0[1]))
        return float(-((swing + 180) % 360 - 180))

    def calibration_sweep(self, n: int = 3000) -> np.ndarray:
        """Raw samples (gauss) of the robot turned through all orientations, far from
        metal: the recording its calibration is fitted from."""
        directions = self.rng.normal(size=(n, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        true = directions * TOTAL_GA
        return true @ self.soft_iron.T + self.hard_iron_ga + self.rng.normal(0, self.noise_ga, (n, 3))


def tilt_matrix(roll_deg: float, pitch_deg: float) -> np.ndarray:
    """The tilted robot's axes (columns: forward, left, up) in the level robot frame: pitched
    nose up by ``pitch_deg`` about its left axis, then rolled right side down by ``roll_deg``
    about its forward axis."""
    th, ph = math.radians(pitch_deg), math.radians(roll_deg)
    pitch = np.array([[math.cos(th), 0.0, -math.sin(th)], [0.0, 1.0, 0.0], [math.sin(th), 0.0, math.cos(th)]])
    roll = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(ph), -math.sin(ph)], [0.0, math.sin(ph), math.cos(ph)]])
    return pitch @ roll


def horizontal_field_ga() -> float:
    """The earth's horizontal field at the simulated place (gauss)."""
    return TOTAL_GA * math.cos(math.radians(INCLINATION_DEG))


def tilt_heading_error_per_deg() -> float:
    """A level-assumed heading's worst error per degree of tilt at the simulated place:
    tan(inclination) (deg per deg), 1.15 at 49 degrees."""
    return math.tan(math.radians(INCLINATION_DEG))


def metal_from_quads(quads) -> list[MetalObject]:
    """The compass disturbers of a world: every face of a vending machine or a car."""
    out = []
    for q in quads:
        if q.metal and q.kind in ("vending", "car"):
            c = q.center
            out.append(MetalObject(float(c[0]), float(c[1]), 0.02 if q.kind == "car" else 0.03))
    return out


def to_hmc_counts(field_ga: np.ndarray, lsb_per_gauss: float = HMC_LSB_PER_GAUSS) -> np.ndarray:
    """Raw HMC5883L counts: rounded, and -4096 on any axis outside -2048..2047."""
    counts = np.rint(np.asarray(field_ga) * lsb_per_gauss).astype(np.int64)
    lo, hi = COUNT_RANGE
    return np.where((counts < lo) | (counts > hi), OVERFLOW, counts)


def platform_series(profile, t_s: np.ndarray, speed_mps: np.ndarray, rng: np.random.Generator,
                    max_speed_mps: float = 1.5) -> dict:
    """What the platform does to the chip at the times ``t_s`` (s) for the compass ``profile``
    (:class:`sim.profiles.CompassProfile`): ``roll_deg`` and ``pitch_deg`` (each a Gauss-Markov
    process), ``motor_ga`` (n, 3) a field in the robot's frame that follows the speed, and
    ``drift_ga`` (n, 3) the hard-iron offset's drift in the chip's frame. A term that the profile
    leaves at zero draws nothing from ``rng`` (a default profile's session is as before)."""
    n = len(t_s)
    out = {"roll_deg": np.zeros(n), "pitch_deg": np.zeros(n), "motor_ga": None, "drift_ga": None}
    if profile.tilt_sigma_deg > 0 and n:
        dt = np.diff(t_s, prepend=t_s[0])
        for key in ("roll_deg", "pitch_deg"):
            x = np.empty(n)
            x[0] = rng.normal(0.0, profile.tilt_sigma_deg)
            steps = rng.normal(0.0, 1.0, n)
            for i in range(1, n):
                phi = math.exp(-dt[i] / profile.tilt_tau_s)
                x[i] = phi * x[i - 1] + math.sqrt(1 - phi * phi) * profile.tilt_sigma_deg * steps[i]
            out[key] = x
    if profile.motor_field_uT > 0:
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        share = np.clip(np.asarray(speed_mps, float) / max_speed_mps, 0.0, 1.0)
        out["motor_ga"] = share[:, None] * direction[None, :] * profile.motor_field_uT / 100.0
    if profile.hard_iron_drift_uT_per_h > 0:
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        out["drift_ga"] = (np.asarray(t_s, float) / 3600.0)[:, None] * direction[None, :] \
            * profile.hard_iron_drift_uT_per_h / 100.0
    return out


ACCEL_RATE_HZ = 100.0
ACCEL_LSB_PER_G = 16384.0          # the MPU-6050 at +-2 g
G_MPS2 = 9.80665


def accel_counts(traj, t_s: np.ndarray, tc: np.ndarray, roll_deg: np.ndarray, pitch_deg: np.ndarray,
                 noise_mg: float, rng: np.random.Generator) -> np.ndarray:
    """The MPU-6050's raw counts (n, 3; robot axes, x forward, y left, z up) at the times ``t_s``:
    the specific force of the platform (its acceleration along the track, the centripetal
    speed x yaw rate, and gravity) on a robot rolled and pitched as ``roll_deg``/``pitch_deg`` at
    the compass's times ``tc`` (the same tilt the compass feels), plus white noise."""
    speed = np.interp(t_s, traj.t, traj.speed_mps)
    along = np.interp(t_s, traj.t, np.gradient(traj.speed_mps, traj.t))
    yaw = np.radians(np.interp(t_s, traj.t, traj.yaw_rate_dps))
    roll, pitch = np.interp(t_s, tc, roll_deg), np.interp(t_s, tc, pitch_deg)
    out = np.empty((len(t_s), 3))
    for i in range(len(t_s)):
        level = np.array([along[i], -speed[i] * yaw[i], G_MPS2])
        out[i] = tilt_matrix(float(roll[i]), float(pitch[i])).T @ level if roll[i] or pitch[i] else level
    if noise_mg:
        out = out + rng.normal(0.0, noise_mg / 1000.0 * G_MPS2, out.shape)
    return np.clip(np.rint(out / G_MPS2 * ACCEL_LSB_PER_G), -32768, 32767).astype(np.int64)
