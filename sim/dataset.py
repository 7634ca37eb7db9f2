"""The paper's data set, simulated: geotagged 320x240 images with labelled landmark boxes.

Layout of a data set folder (the same for a user's own data, see ``edge import dataset``):

    DIR/dataset.json        what it is: source, seed, counts, camera, datum, classes
    DIR/images/NNNNNN.jpg   320 x 240 JPEG
    DIR/annotations.json    COCO: images, annotations (bbox [x, y, w, h] pixels from the
                            top-left corner), categories (the nine classes, ids 1-9)
    DIR/geotags.csv         file, latitude, longitude, compass (magnetic, degrees
                            clockwise from magnetic north) as the robot's GPS and compass
                            reported them; for simulated data also the truth: east_m,
                            north_m, up_m, heading_true_deg, heading_mag_deg, lat, lon, area
    DIR/splits/train.txt, DIR/splits/test.txt   file names, one per line

As in the paper, the geotag is what the sensors said (a consumer GPS: about 4.9 m mean
error; a calibrated compass: about 2 degrees, more near metal), and the split is random.

Viewpoints: most images look at a landmark chosen so that classes stay balanced, from
3 to 30 m within 60 degrees of its facing (as a person pushing the robot and taking
pictures would); the rest look along the street. Pedestrians and passing cars occlude.
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from edge.angles import wrap_360
from edge.geodesy import local_to_geodetic

from .camera import CameraPose, Intrinsics
from .compass_model import CompassSimulator, magnetic_from_true, metal_from_quads
from .gps_model import open_sky_error
from .landmark_art import CLASSES
from .render import Conditions, Renderer
from .world import ROAD_HALF_M, World, build_world, car_quads, person_quad

PAPER_SIZES = {"paper": (1625, 1198), "small": (120, 88), "tiny": (16, 12)}
"""Images and training images per preset: the paper's 1625 / 1198, and small ones for
quick looks and tests."""
COMPASS_NOISE_DEG = 2.0


@dataclass
class Sample:
    index: int
    area: str
    pose: CameraPose
    conditions: Conditions
    people: list[tuple[float, float, int]]  # east, north, sprite
    cars: list[tuple[float, float, float, int]]  # u, v, direction, texture set
    seed: int


def sample_viewpoints(world: World, n: int, rng: np.random.Generator) -> list[Sample]:
    """Camera poses, conditions and occluders for ``n`` images."""
    by_area = {a.name: [lm for lm in world.landmarks if lm.area == a.name] for a in world.areas}
    class_count = {c: 0 for c in CLASSES}
    samples = []
    while len(samples) < n:
        area = world.areas[len(samples) % 2]
        half = area.length_m / 2
        lms = by_area[area.name]
        if rng.random() < 0.85:
            # The least seen class of this area, one of its instances.
            # sorted() first: a set's order changes between processes, the draws must not.
            present = sorted(sorted({lm.cls for lm in lms}), key=lambda c: class_count[c] + rng.random())
            cls = present[0]
            lm = rng.choice([x for x in lms if x.cls == cls])
            pose = _view_of(world, area, lm, rng)
            if pose is None:
                continue
            class_count[cls] += 1
        else:
            u = rng.uniform(-half, half)
            v = rng.choice([rng.uniform(3.9, 6.2), rng.uniform(-6.2, -3.9), rng.uniform(-3.0, 3.0)])
            e, nn = area.to_enu(u, v)
            heading = wrap_360(area.heading_of(rng.choice([-1, 1])) + rng.normal(0, 20))
            pose = _pose(e, nn, heading, rng)
        samples.append(Sample(len(samples), area.name, pose, Conditions.sample(rng),
                              _people(world, area, pose, rng), _cars(area, pose, rng), int(rng.integers(2**31))))
    return samples


def _pose(east, north, heading, rng) -> CameraPose:
    return CameraPose(float(east), float(north), float(rng.uniform(1.1, 1.4)), float(heading),
                      float(rng.normal(0, 1.5)), float(rng.normal(0, 1.0)))


def _view_of(world: World, area, lm, rng) -> CameraPose | None:
    half = area.length_m / 2
    # Small signs are photographed from closer: at most 25 times their size away.
    far = float(np.clip(25.0 * max(lm.width_m, lm.height_m), 12.0, 30.0))
    for _ in range(30):
        dist = float(rng.uniform(3.0, far) if rng.random() < 0.3 else rng.uniform(4.0, 0.7 * far))
        if lm.facing_deg is None:  # a ground marking: from behind it, along the road
            lu, lv = area.to_local(lm.east_m, lm.north_m)
            direction = 1 if rng.random() < 0.7 else -1
            u = lu - direction * dist * 0.6
            v = lv + rng.uniform(-1.5, 1.5)
        else:
            bearing = math.radians(lm.facing_deg + rng.uniform(-60, 60))
            e = lm.east_m + dist * math.sin(bearing)
            nn = lm.north_m + dist * math.cos(bearing)
            u, v = area.to_local(e, nn)
        u, v = float(u), float(v)
        if not (-half <= u <= half and -6.2 <= v <= 6.2):
            continue
        e, nn = area.to_enu(u, v)
        look = math.degrees(math.atan2(lm.east_m - e, lm.north_m - nn))
        heading = wrap_360(look + rng.normal(0, 12))
        return _pose(e, nn, heading, rng)
    return None


def _people(world, area, pose, rng) -> list[tuple[float, float, int]]:
    out = []
    for _ in range(int(rng.choice([0, 0, 1, 1, 2, 3]))):
        d = rng.uniform(2.5, 25.0)
        ang = math.radians(pose.heading_deg + rng.uniform(-30, 30))
        e, n = pose.east_m + d * math.sin(ang), pose.north_m + d * math.cos(ang)
        u, v = area.to_local(e, n)
        v = float(np.clip(v, -6.2, 6.2)) if abs(v) > ROAD_HALF_M else float(np.sign(v or 1) * rng.uniform(4, 6.2))
        e, n = area.to_enu(u, v)
        out.append((float(e), float(n), int(rng.integers(len(world.people)))))
    return out


def _cars(area, pose, rng) -> list[tuple[float, float, float, int]]:
    out = []
    u0, _ = area.to_local(pose.east_m, pose.north_m)
    for _ in range(int(rng.choice([0, 0, 0, 1, 1, 2]))):
        direction = float(rng.choice([-1, 1]))
        out.append((float(u0 + rng.uniform(-25, 25)), direction * 1.7, direction, int(rng.integers(6))))
    return out


def occluders(world: World, sample: Sample):
    area = world.area(sample.area)
    quads = []
    for u, v, d, k in sample.cars:
        quads += car_quads(world, area, u, v, d, k)
    for e, n, k in sample.people:
        quads.append(person_quad(world, e, n, (sample.pose.east_m, sample.pose.north_m), k))
    return quads


# -- generation ---------------------------------------------------------------------------

_WORKER: dict = {}


def _init_worker(world_seed: int) -> None:
    world = build_world(world_seed)
    _WORKER["world"] = world
    _WORKER["renderer"] = Renderer(world)


def _render_one(args) -> tuple[int, bytes, list]:
    sample, out_dir = args
    world, renderer = _WORKER["world"], _WORKER["renderer"]
    rng = np.random.default_rng(sample.seed)
    frame = renderer.render(sample.pose, sample.conditions, occluders(world, sample), rng)
    name = f"{sample.index:06d}.jpg"
    (Path(out_dir) / "images" / name).write_bytes(frame.jpeg)
    boxes = [(b.cls, b.xywh, b.visible, b.landmark) for b in frame.boxes]
    return sample.index, name, boxes


def generate_dataset(out_dir: str | os.PathLike, seed: int = 0, preset: str = "paper", workers: int = 2,
                     progress=print) -> dict:
    """Write a simulated data set; returns its summary (also in dataset.json)."""
    n, n_train = PAPER_SIZES[preset]
    out = Path(out_dir)
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "splits").mkdir(exist_ok=True)
    started = time.monotonic()
    world = build_world(seed)
    rng = np.random.default_rng(seed + 1)
    samples = sample_viewpoints(world, n, rng)
    compass = CompassSimulator.typical(np.random.default_rng(seed + 2), metal_from_quads(world.quads))
    results: dict[int, tuple] = {}
    jobs = [(s, str(out)) for s in samples]
    # forkserver, not fork: a process with threads (onnxruntime's, a test run's) can fork a child
    # that waits for ever on a lock another thread held (the suite saw a session render hang)
    ctx = get_context("forkserver")
    with ctx.Pool(max(workers, 1), initializer=_init_worker, initargs=(seed,)) as pool:
        for k, (index, name, boxes) in enumerate(pool.imap_unordered(_render_one, jobs, chunksize=8), 1):
            results[index] = (name, boxes)
            if progress and (k % 100 == 0 or k == n):
                rate = k / (time.monotonic() - started)
                progress(f"  rendered {k}/{n} images ({rate:.1f}/s, {(n - k) / rate:.0f} s left)")
    order = np.random.default_rng(seed + 3).permutation(n)
    train = sorted(int(i) for i in order[:n_train])
    test = sorted(int(i) for i in order[n_train:])
    summary = _write_annotations(out, world, samples, results, compass, seed, train, test, preset)
    (out / "dataset.json").write_text(json.dumps(summary, indent=1) + "\n")  # same seed, same bytes
    summary["seconds"] = round(time.monotonic() - started, 1)
    return summary


def _write_annotations(out: Path, world: World, samples, results, compass, seed, train, test, preset) -> dict:
    intr = Intrinsics()
    categories = [{"id": i + 1, "name": c, "supercategory": "landmark"} for i, c in enumerate(CLASSES)]
    cat_id = {c["name"]: c["id"] for c in categories}
    images, annotations = [], []
    rng = np.random.default_rng(seed + 4)
    train_set = set(train)
    train_boxes = {c: 0 for c in CLASSES}
    with open(out / "geotags.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["file", "latitude", "longitude", "compass", "east_m", "north_m", "up_m",
                         "heading_true_deg", "heading_mag_deg", "true_latitude", "true_longitude", "area",
                         "gps_error_m", "compass_error_deg"])
        for s in samples:
            name, boxes = results[s.index]
            images.append({"id": s.index + 1, "file_name": f"images/{name}", "width": intr.width,
                           "height": intr.height})
            for cls, (x, y, w, h), visible, lm in boxes:
                annotations.append({"id": len(annotations) + 1, "image_id": s.index + 1, "category_id": cat_id[cls],
                                    "bbox": [round(x, 2), round(y, 2), round(w, 2), round(h, 2)],
                                    "area": round(w * h, 2), "iscrowd": 0, "landmark": lm,
                                    "visible": round(visible, 3)})
                if s.index in train_set:
                    train_boxes[cls] += 1
            pose = s.pose
            err = open_sky_error(rng)
            lat, lon = local_to_geodetic(pose.east_m + err[0], pose.north_m + err[1], world.datum)
            tlat, tlon = local_to_geodetic(pose.east_m, pose.north_m, world.datum)
            heading_mag = float(magnetic_from_true(pose.heading_deg))
            c_err = compass.heading_error_deg(pose.heading_deg, pose.east_m, pose.north_m) + rng.normal(0, COMPASS_NOISE_DEG)
            writer.writerow([f"images/{name}", f"{lat:.8f}", f"{lon:.8f}", f"{wrap_360(heading_mag + c_err):.2f}",
                             f"{pose.east_m:.3f}", f"{pose.north_m:.3f}", f"{pose.up_m:.3f}",
                             f"{pose.heading_deg:.2f}", f"{heading_mag:.2f}", f"{tlat:.8f}", f"{tlon:.8f}",
                             s.area, f"{math.hypot(*err):.2f}", f"{c_err:.2f}"])
    coco = {"info": {"description": f"edge simulated data set, preset {preset}, seed {seed}"},
            "images": images, "annotations": annotations, "categories": categories}
    (out / "annotations.json").write_text(json.dumps(coco) + "\n")
    (out / "splits" / "train.txt").write_text("".join(f"images/{results[i][0]}\n" for i in train))
    (out / "splits" / "test.txt").write_text("".join(f"images/{results[i][0]}\n" for i in test))
    world.write_landmark_map(out / "landmarks.json")
    return {
        "source": "simulated", "preset": preset, "seed": seed, "images": len(images), "train": len(train),
        "test": len(test), "boxes": len(annotations), "train_boxes_per_class": train_boxes,
        "classes": list(CLASSES), "camera": intr.to_json(), "datum": world.landmark_map()["datum"],
        "areas": {a.name: sum(1 for s in samples if s.area == a.name) for a in world.areas},
    }
