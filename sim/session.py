"""Simulated sessions: what a robot's sensors would have recorded on a drive.

``generate_session`` drives the wheelchair through one area and writes, in time order,
the camera frames (rendered), the GPS receiver's serial bytes (NMEA from the project's
own emulator, each sentence at the moment its last byte would arrive at 4800 baud),
the compass chip's raw HMC5883L counts at 75 Hz, the truth, and the labelled spans of
GPS and compass degradation.

Scenarios: ``clear`` (open-sky GPS), ``urban-canyon`` (multipath jumps near facades),
``outage`` (no fix for minutes), ``drift`` (slow offsets), ``magnetic-disturbance``
(steel near the path pulls the compass).
"""

from __future__ import annotations

import datetime as dt
import math
import time
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from edge.compass.calibration import fit_calibration
from edge.geodesy import local_to_geodetic
from edge.lever_arm import SIMULATOR_FORWARD_M, LeverArm
from edge.session.writer import SessionWriter
from firmware_bridge.compass.hmc5883l import RATES_HZ as HMC_RATES_HZ
from firmware_bridge.nmea.encode import encode_epoch

from .camera import CameraPose, Intrinsics
from .compass_model import (ACCEL_LSB_PER_G, ACCEL_RATE_HZ, HMC_LSB_PER_GAUSS, CompassSimulator, MetalObject,
                            accel_counts, horizontal_field_ga, magnetic_from_true, metal_from_quads, platform_series,
                            to_hmc_counts)
from .gps_model import GRADES, GpsSimulator, schedule
from .motion import MAX_SPEED_MPS, survey_duration_s, survey_path, wheelchair_path
from .profiles import CompassProfile, GpsProfile
from .render import Conditions, Renderer
from .world import World, build_world, car_quads, person_quad

SCENARIOS = ("clear", "urban-canyon", "outage", "drift", "magnetic-disturbance", "survey")
GPS_GRADES = ("consumer", "rtk")
WORLD_SEED = 0  # sessions happen in the surveyed world (sim/data/landmarks-seed0.json)
COMPASS_HZ = CompassProfile.rate_hz   # the default profile's
GPS_BAUD = GpsProfile.baud
GPS_SENTENCES = ("GGA", "RMC", "VTG", "GSA")
COMPASS_DISTURBED_DEG = 3.0
EPOCH = dt.datetime(1970, 1, 1, tzinfo=dt.timezone.utc)


@dataclass
class Agent:
    """A pedestrian on a sidewalk or a car on the road, moving along the street."""

    kind: str
    u0: float
    v: float
    speed: float  # m/s along +u (negative: along -u)
    sprite: int

    def u_at(self, t: float, half: float) -> float:
        span = 2 * half
        return (self.u0 + self.speed * t + half) % span - half


def _agents(rng, half) -> list[Agent]:
    out = []
    for _ in range(int(rng.integers(4, 9))):
        side = rng.choice([-1, 1])
        out.append(Agent("person", float(rng.uniform(-half, half)), float(side * rng.uniform(4.2, 6.0)),
                         float(rng.choice([-1, 1]) * rng.uniform(0.8, 1.5)), int(rng.integers(16))))
    for _ in range(int(rng.integers(1, 4))):
        direction = rng.choice([-1, 1])
        out.append(Agent("car", float(rng.uniform(-half, half)), float(direction * 1.7),
                         float(direction * rng.uniform(5, 10)), int(rng.integers(6))))
    return out


_WORKER: dict = {}


def _init(world_seed: int) -> None:
    world = build_world(world_seed)
    _WORKER.update(world=world, renderer=Renderer(world))


def _render(job):
    k, pose, cond, occ_spec, seed = job
    world: World = _WORKER["world"]
    area = world.area_at(pose.east_m, pose.north_m)
    quads = []
    for kind, a, b, c, d in occ_spec:
        if kind == "car":
            quads += car_quads(world, area, a, b, c, d)
        else:
            quads.append(person_quad(world, a, b, (pose.east_m, pose.north_m), d))
    frame = _WORKER["renderer"].render(pose, cond, quads, np.random.default_rng(seed))
    return k, frame.jpeg, [(bx.cls, bx.xywh, bx.landmark) for bx in frame.boxes]


def _compass_spans(t, errors) -> list[dict]:
    spans, start = [], None
    for ti, e in zip(t, errors, strict=True):
        if abs(e) > COMPASS_DISTURBED_DEG and start is None:
            start = ti
        elif abs(e) <= COMPASS_DISTURBED_DEG and start is not None:
            if ti - start >= 0.5:
                spans.append({"sensor": "compass", "kind": "magnetic-disturbance", "start_s": float(start),
                              "end_s": float(ti), "revealed": False})
            start = None
    if start is not None:
        spans.append({"sensor": "compass", "kind": "magnetic-disturbance", "start_s": float(start),
                      "end_s": float(t[-1]), "revealed": False})
    return spans


def generate_session(out: str | Path, scenario: str, duration_s: float, seed: int, camera_hz: float = 10.0,
                     workers: int = 2, progress=print, camera: bool = True, outage_s: float | None = None,
                     gps_grade: str = "consumer", gps_profile: GpsProfile | None = None,
                     compass_profile: CompassProfile | None = None) -> dict:
    """Write a session; ``camera=False`` leaves the camera out (sensor studies only);
    ``outage_s`` fixes the length of the first GPS outage (scenario ``outage``). Scenario
    ``survey``: a mapping drive along both sidewalks of the seed's area (even: area1, odd:
    area2), both ways, no stops, open sky (about 240 s; ``edge map build`` takes it);
    ``gps_grade``: ``consumer`` (the paper's receiver) or ``rtk`` (a survey-grade receiver);
    ``gps_profile`` and ``compass_profile`` (:mod:`sim.profiles`): another receiver, another compass
    and platform (a GPS profile replaces the grade)."""
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; choose from {', '.join(SCENARIOS)}")
    if not 2 <= camera_hz <= 30:
        raise ValueError("camera rate must be 2-30 frames/s")
    if duration_s <= 2:
        raise ValueError("a session lasts more than 2 s")
    if gps_profile is not None and gps_grade != "consumer":
        raise ValueError("--gps-grade and --gps-profile both name the receiver: give one")
    if gps_grade not in GRADES:
        raise ValueError(f"unknown GPS grade {gps_grade!r}; choose from {', '.join(GRADES)}")
    gp = gps_profile or GRADES[gps_grade]
    cp = compass_profile or CompassProfile()
    started = time.monotonic()
    world = build_world(WORLD_SEED)
    rng = np.random.default_rng(seed)
    area = world.areas[seed % 2]
    half = area.length_m / 2
    if scenario == "survey":
        need = survey_duration_s(area, world.crossings.get(area.name, []), seed)
        if duration_s < need:
            raise ValueError(f"the survey of {area.name} (seed {seed}) takes {need:.0f} s: give --duration "
                             f"{math.ceil(need)} or more")
    path = survey_path if scenario == "survey" else wheelchair_path
    traj = path(area, world.crossings.get(area.name, []), duration_s, np.random.default_rng(seed + 1))
    start_utc = dt.datetime(2026, 12, 13, 1, 0, tzinfo=dt.timezone.utc) + dt.timedelta(minutes=7 * (seed % 300))
    t0_ns = int((start_utc - EPOCH).total_seconds() * 1e9)

    def ns(t: float) -> int:
        return t0_ns + int(round(t * 1e9))

    # Sensors.
    sentences = GPS_SENTENCES + (("GST",) if gp.sends_gst else ())
    if outage_s is not None and scenario != "outage":
        raise ValueError("--outage-s belongs to the outage scenario")
    gps_spans = schedule(scenario, duration_s, np.random.default_rng(seed + 2), tuple(area.left), outage_s, gp)
    gps = GpsSimulator(world.datum, start_utc, np.random.default_rng(seed + 3), gps_spans, profile=gp)
    metal = metal_from_quads(world.quads)
    if scenario == "magnetic-disturbance":
        for _ in range(8):  # steel plates, bins, parked machinery by the path
            k = int(rng.integers(len(traj.t)))
            off = rng.choice([-1, 1]) * rng.uniform(0.7, 1.3)
            h = math.radians(traj.heading_deg[k])
            metal.append(MetalObject(float(traj.east[k] + off * math.cos(h)), float(traj.north[k] - off * math.sin(h)),
                                     float(rng.uniform(0.03, 0.06))))
    compass = CompassSimulator.typical(np.random.default_rng(seed + 4), metal)
    if cp.noise_deg != CompassProfile.noise_deg:       # the default stays 0.0015 G exactly
        compass.noise_ga = math.radians(cp.noise_deg) * horizontal_field_ga()
    calibration = fit_calibration(compass.calibration_sweep(), source="simulated calibration sweep")
    cond = Conditions.sample(np.random.default_rng(seed + 5))
    intr = Intrinsics()
    mount_h = float(rng.uniform(1.15, 1.35))
    agents = _agents(np.random.default_rng(seed + 6), half)

    metadata = {
        "scenario": scenario, "seed": seed, "duration_s": duration_s, "start_utc": start_utc.isoformat(),
        "area": area.name, "datum": world.landmark_map()["datum"], "world_seed": WORLD_SEED,
        "camera": intr.to_json(), "camera_hz": camera_hz, "camera_height_m": mount_h,
        "camera_mount": LeverArm(SIMULATOR_FORWARD_M, 0.0).to_json(),
        "gps": {"receiver": gp.receiver, "grade": gps_grade, "baud": gp.baud, "rate_hz": gp.rate_hz,
                "sentences": list(sentences), "profile": gp.to_json()},
        "compass": {"chip": "hmc5883l", "lsb_per_gauss": HMC_LSB_PER_GAUSS, "rate_hz": cp.rate_hz,
                    "profile": cp.to_json()},
        "conditions": cond.__dict__, "generator": "edge simulate session",
    }
    writer = SessionWriter(out, metadata)
    writer.camera_calibration(ns(0.0), intr.to_json())
    writer.write("/compass/config", ns(0.0), {
        "chip": "hmc5883l", "address": 0x1E, "lsb_per_gauss": HMC_LSB_PER_GAUSS, "rate_hz": cp.rate_hz,
        "registers": {"cra": 0x60 | HMC_RATES_HZ.index(cp.rate_hz) << 2, "crb": 0x20, "mode": 0x00}, "calibration": calibration.to_json(),
        "declination_deg": compass.declination_deg})

    # Compass and truth timelines.
    tc = np.arange(0.0, duration_s, 1.0 / cp.rate_hz)
    states = [traj.at(float(t)) for t in tc]
    platform = platform_series(cp, tc, np.array([s["speed_mps"] for s in states]), np.random.default_rng(seed + 8),
                               MAX_SPEED_MPS)
    counts, errors = [], []
    for i, s in enumerate(states):
        counts.append(to_hmc_counts(compass.field_chip(
            s["heading_deg"], s["east"], s["north"], roll_deg=float(platform["roll_deg"][i]),
            pitch_deg=float(platform["pitch_deg"][i]),
            robot_extra_ga=None if platform["motor_ga"] is None else platform["motor_ga"][i],
            hard_iron_extra_ga=None if platform["drift_ga"] is None else platform["drift_ga"][i])))
        errors.append(compass.heading_error_deg(s["heading_deg"], s["east"], s["north"]))
    labels = [d.to_json() for d in gps_spans] + _compass_spans(tc, errors)
    events: list[tuple[float, int, str, object]] = []  # (t, order, kind, payload)
    for t, c in zip(tc, counts, strict=True):
        events.append((float(t), 1, "compass", c))
    if cp.accelerometer:
        writer.write("/imu/config", ns(0.0), {"chip": "mpu6050", "address": 0x68, "lsb_per_g": ACCEL_LSB_PER_G,
                                             "range_g": 2.0, "rate_hz": ACCEL_RATE_HZ,
                                             "orientation": "x=forward,y=left,z=up"})
        ta = np.arange(0.0, duration_s, 1.0 / ACCEL_RATE_HZ)
        for t, c in zip(ta, accel_counts(traj, ta, tc, platform["roll_deg"], platform["pitch_deg"], cp.accel_noise_mg,
                                         np.random.default_rng(seed + 9))):
            events.append((float(t), 1, "accel", c))
    for t in np.arange(0.0, duration_s, 0.1):
        events.append((float(t), 0, "truth", traj.at(float(t))))
    gps_times = np.arange(1.0, duration_s, 1.0 / gp.rate_hz)
    for t in gps_times:
        s = traj.at(float(t))
        fix, _ = gps.fix_at(float(t), np.array([s["east"], s["north"], 0.0]), s["heading_deg"], s["speed_mps"])
        arrival = float(t) + gp.latency_s
        for sentence in encode_epoch(fix, sentences, "GP"):
            arrival += len(sentence) * 10 / gp.baud
            events.append((arrival, 2, "nmea", sentence))
        if arrival > t + 1.0 / gp.rate_hz + gp.latency_s:
            raise ValueError(f"GPS profile {gp.name}: at {gp.baud} baud an epoch's sentences take "
                             f"{arrival - t - gp.latency_s:.2f} s, more than its period of {1 / gp.rate_hz:.2f} s: "
                             f"raise baud or lower rate_hz")
    for span in labels:
        events.append((span["start_s"], 0, "label", span))
    events.sort(key=lambda e: (e[0], e[1]))

    # Camera frames, rendered in parallel, merged into the timeline in order.
    frame_t = np.arange(0.0, duration_s, 1.0 / camera_hz) if camera else np.zeros(0)
    jobs = []
    frame_rng = np.random.default_rng(seed + 7)
    for k, t in enumerate(frame_t):
        s = traj.at(float(t))
        h = math.radians(s["heading_deg"])
        pose = CameraPose(s["east"] + SIMULATOR_FORWARD_M * math.sin(h), s["north"] + SIMULATOR_FORWARD_M * math.cos(h),
                          mount_h, s["heading_deg"],
                          float(0.6 * math.sin(2.1 * t) + frame_rng.normal(0, 0.3)),
                          float(0.4 * math.sin(1.3 * t + 1) + frame_rng.normal(0, 0.2)))
        blur = abs(s["yaw_rate_dps"]) * 0.02 * intr.fx / 57.3 + s["speed_mps"] * 0.5
        fcond = Conditions(**{**cond.__dict__, "blur_px": float(min(blur, 6.0)), "blur_angle_deg": 0.0})
        occ = []
        for a in agents:
            u = a.u_at(float(t), half + 30)
            e, n = area.to_enu(u, a.v)
            if math.hypot(float(e) - pose.east_m, float(n) - pose.north_m) < 45:
                if a.kind == "car":
                    occ.append(("car", u, a.v, math.copysign(1, a.speed), a.sprite))
                else:
                    occ.append(("person", float(e), float(n), 0, a.sprite))
        jobs.append((k, pose, fcond, occ, int(frame_rng.integers(2**31))))
    # forkserver, not fork: a process with threads (onnxruntime's, a test run's) can fork a child
    # that waits for ever on a lock another thread held (the suite saw a session render hang)
    ctx = get_context("forkserver")
    e_i = 0
    boxes_total = 0
    with ctx.Pool(max(workers, 1) if jobs else 1, initializer=_init if jobs else None,
                  initargs=(WORLD_SEED,) if jobs else ()) as pool:
        for done, (k, jpeg, boxes) in enumerate(pool.imap(_render, jobs, chunksize=4), 1):
            t = float(frame_t[k]) + 0.02  # exposure and readout
            while e_i < len(events) and events[e_i][0] <= t:
                _write_event(writer, ns, world, events[e_i])
                e_i += 1
            writer.image(ns(t), jpeg)
            boxes_total += len(boxes)
            if progress and (done % 100 == 0 or done == len(jobs)):
                rate = done / (time.monotonic() - started)
                progress(f"  {done}/{len(jobs)} frames ({rate:.1f}/s)")
    for event in events[e_i:]:
        _write_event(writer, ns, world, event)
    writer.close()
    return {"file": str(out), "scenario": scenario, "seed": seed, "duration_s": duration_s, "area": area.name,
            "frames": len(frame_t), "camera_hz": camera_hz, "compass_samples": len(tc),
            "gps_epochs": len(gps_times), "labels": labels, "boxes": boxes_total, "counts": writer.counts,
            "seconds": round(time.monotonic() - started, 1)}


def _write_event(writer: SessionWriter, ns, world: World, event) -> None:
    t, _, kind, payload = event
    if kind == "compass":
        writer.compass(ns(t), payload, overflow=bool(np.any(payload == -4096)))
    elif kind == "accel":
        writer.accel(ns(t), payload)
    elif kind == "nmea":
        writer.nmea(ns(t), payload)
    elif kind == "label":
        writer.write("/labels/degradation", ns(t), payload)
    elif kind == "truth":
        s = payload
        lat, lon = local_to_geodetic(s["east"], s["north"], world.datum)
        alt = world.datum.alt_m
        writer.location(ns(t), float(lat), float(lon), float(alt), s["heading_deg"])
        writer.write("/truth/state", ns(t), {
            "east_m": s["east"], "north_m": s["north"], "up_m": 0.0, "heading_true_deg": s["heading_deg"],
            "heading_mag_deg": float(magnetic_from_true(s["heading_deg"])), "speed_mps": s["speed_mps"],
            "yaw_rate_dps": s["yaw_rate_dps"], "area": world.area_at(s["east"], s["north"]).name})
