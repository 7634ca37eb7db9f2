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

from edge.angles import magnetic_from_true_deg, wrap_360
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

    def field_chip(self, heading_true_deg: float, east: float, north: float, noise: bool = True) -> np.ndarray:
        """What the chip measures (gauss, chip axes) on a level robot at (east, north)."""
        b = self.earth_field_enu() + self.disturbance_enu(east, north)
        psi = math.radians(heading_true_deg)
        # ENU to robot (x forward, y left, z up) for a robot facing psi from true north.
        fwd = np.array([math.sin(psi), math.cos(psi), 0.0])
        left = np.array([-math.cos(psi), math.sin(psi), 0.0])
        robot = np.array([b @ fwd, b @ left, b[2]])
        chip = self.mounting.T @ robot
        measured = self.soft_iron @ chip + self.hard_iron_ga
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
