"""Visual odometry on the ground plane (edge/odometry/visual.py, edge/adapters/odometry.py):
frames the simulator renders along a sidewalk (moving, standing, turning, with the platform's
pitch and roll wobble) against the motion they were rendered with; and what it refuses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edge.adapters.odometry import OdometryAdapter
from edge.fusion.measurements import Model
from edge.intrinsics import CameraIntrinsics
from edge.loop.config import OdometryConfig
from edge.odometry.visual import VisualOdometry
from sim.camera import CameraPose, Intrinsics
from sim.render import Conditions, Renderer
from sim.world import build_world

pytestmark = pytest.mark.slow      # a world and 33 rendered frames: 10 s

HEIGHT_M = 1.22
HZ = 10.0


@pytest.fixture(scope="module")
def renderer():
    return Renderer(build_world(0))


def _render(renderer, along_m: float, hz: float, plan, rng_seed: int, frame_seed: int):
    """(t, jpeg, forward m from the start, heading deg) of frames at ``hz`` along the first
    area's sidewalk from ``along_m``: ``plan`` a (speed m/s, yaw rate deg/s) per frame after the
    first, with the platform's pitch and roll wobble."""
    area = renderer.world.areas[0]
    h = area.heading_of(+1)
    e, n = (float(x) for x in area.to_enu(along_m, -1.0))
    rng = np.random.default_rng(rng_seed)
    out, s = [], 0.0
    for k, (speed, yaw_rate) in enumerate([(0.0, 0.0)] + list(plan)):
        if k:
            h_mid = h + 0.5 * yaw_rate / hz
            e += speed / hz * math.sin(math.radians(h_mid))
            n += speed / hz * math.cos(math.radians(h_mid))
            h += yaw_rate / hz
            s += speed / hz
        pose = CameraPose(e, n, HEIGHT_M, h, float(rng.normal(0, 0.3)), float(rng.normal(0, 0.2)))
        frame = renderer.render(pose, Conditions(), rng=np.random.default_rng(frame_seed + k))
        out.append((k / hz, frame.jpeg, s, h))
    return out


@pytest.fixture(scope="module")
def drive(renderer):
    """Frames at 10 Hz: 8 moving at 1.2 m/s, 4 standing, 5 turning right at 20 deg/s while
    moving at 1.0 m/s."""
    return _render(renderer, -12.0, HZ, [(1.2, 0.0)] * 8 + [(0.0, 0.0)] * 4 + [(1.0, 20.0)] * 5, 5, 100)


@pytest.fixture(scope="module")
def slow_camera_drive(renderer):
    """Frames at 2 Hz along the same sidewalk at 1.13 m/s: 0.565 m of paving between frames,
    where tracks from rest alias onto the tiles' joints."""
    return _render(renderer, -14.0, 2.0, [(1.13, 0.0)] * 14, 7, 200)


@pytest.fixture(scope="module")
def steps(drive):
    vo = VisualOdometry(CameraIntrinsics.from_json(Intrinsics().to_json()), HEIGHT_M)
    found = [vo.step(jpeg, t) for t, jpeg, _, _ in drive]
    assert found[0] is None                                  # the first frame has nothing to pair with
    return found[1:], vo


def test_speed_and_turn_of_a_rendered_drive(drive, steps):
    found, vo = steps
    assert all(s is not None for s in found), dict(vo.counts)
    truth_speed = [(b[2] - a[2]) * HZ for a, b in zip(drive, drive[1:])]
    truth_yaw = [b[3] - a[3] for a, b in zip(drive, drive[1:])]
    moving = [(s, v) for s, v in zip(found[:8], truth_speed[:8])]
    mean = np.mean([s.speed_mps for s, _ in moving])
    assert mean == pytest.approx(1.2, rel=0.04)              # the scale: the camera's height
    assert max(abs(s.speed_mps - v) for s, v in moving) < 0.3
    standing = [s.speed_mps for s in found[8:12]]
    assert max(abs(v) for v in standing) < 0.06              # standing still reads as still
    turning = found[12:]
    for s, v, yaw in zip(turning, truth_speed[12:], truth_yaw[12:]):
        assert math.degrees(s.motion.yaw_rad) == pytest.approx(yaw, abs=0.5)   # clockwise, as headings
        assert s.speed_mps == pytest.approx(v, abs=0.3)
    for s in found:
        assert s.motion.points >= 30 and s.dt == pytest.approx(0.1)


def test_a_slow_camera_on_paving_reads_the_speed_not_a_tiles_alias(slow_camera_drive, monkeypatch):
    """At 2 frames/s the tracks are also started from seeds (the previous step's motion, and
    forward displacements up to max_speed_mps), and the motion whose homography warps the next
    frame onto the first most closely is taken: every step is the drive's speed. From rest alone
    (the seeds off) the same frames give steps a tile or more short, or none."""
    import edge.odometry.visual as visual

    intr = CameraIntrinsics.from_json(Intrinsics().to_json())

    def speeds():
        vo = VisualOdometry(intr, HEIGHT_M, max_gap_s=0.6)
        found = [vo.step(jpeg, t) for t, jpeg, _, _ in slow_camera_drive]
        return [None if f is None else f.speed_mps for f in found[1:]], vo

    seeded, vo = speeds()
    assert all(v is not None for v in seeded), dict(vo.counts)
    assert max(abs(v - 1.13) for v in seeded) < 0.1, seeded
    assert vo.seeded_steps > 0
    monkeypatch.setattr(visual, "SEED_FLOW_PX", math.inf)          # no seeds: tracks from rest only
    from_rest, vo = speeds()
    assert vo.seeded_steps == 0
    assert any(v is None or abs(v - 1.13) > 0.3 for v in from_rest), from_rest


def test_a_fast_camera_tracks_from_rest_alone(drive, monkeypatch):
    """At 10 frames/s the ground moves a few pixels a frame: on the straight and standing pairs
    no seed is even tried (their cost is not spent); the turn (20 deg/s) moves it further."""
    tried = []
    seeds = VisualOdometry._seeds

    def spy(self, *args):
        tried.append(seeds(self, *args))
        return tried[-1]

    monkeypatch.setattr(VisualOdometry, "_seeds", spy)
    vo = VisualOdometry(CameraIntrinsics.from_json(Intrinsics().to_json()), HEIGHT_M)
    found = [vo.step(jpeg, t) for t, jpeg, _, _ in drive][1:]
    assert len(tried) == len(found) == 17 and all(s is not None for s in found)
    assert not any(tried[:12])                               # moving straight and standing
    assert not any(s.seeded for s in found[:12])
    assert vo.seeded_steps == sum(s.seeded for s in found)


def test_the_adapter_states_a_speed_at_the_pairs_midpoint(steps):
    found, _ = steps
    cfg = OdometryConfig()
    adapter = OdometryAdapter(cfg)
    s = found[3]
    m = adapter.measurement(s, t_arrival=s.t1 + 0.01)
    assert m.model is Model.SPEED and m.sensor == "odometry"
    assert m.t_valid == pytest.approx(0.5 * (s.t0 + s.t1)) and m.t_arrival == pytest.approx(s.t1 + 0.01)
    assert m.z[0] == pytest.approx(s.speed_mps)
    sigma = math.sqrt(m.r[0, 0])
    assert sigma == pytest.approx(math.hypot(cfg.sigma_scale * s.speed_sigma_mps, cfg.sigma_floor_mps))
    assert sigma >= cfg.sigma_floor_mps


def test_gaps_blank_frames_and_wrong_sizes_give_no_step(drive):
    intr = CameraIntrinsics.from_json(Intrinsics().to_json())
    vo = VisualOdometry(intr, HEIGHT_M)
    assert vo.step(drive[0][1], 0.0) is None
    assert vo.step(drive[1][1], 1.0) is None and vo.counts["gap"] == 1     # 1 s apart: not paired
    grey = np.full((240, 320), 128, np.uint8)
    assert vo.step(grey, 1.1) is None and vo.counts["few_tracks"] == 1    # the ground lost (a covered lens)
    assert vo.step(grey, 1.2) is None and vo.counts["few_corners"] == 1   # nothing on the ground to track
    with pytest.raises(ValueError, match="640x480 frame"):
        vo.step(np.zeros((480, 640, 3), np.uint8), 1.3)
    with pytest.raises(ValueError, match="height"):
        VisualOdometry(intr, 0.0)
    with pytest.raises(ValueError, match="sees no ground"):
        VisualOdometry(intr, 1.2, pitch_deg=60.0)


def test_replay_odometry_ahead_gives_the_serial_steps_in_stream_order(drive, steps):
    """The replay's odometry worker (edge/loop/replay.py): steps made on its thread, frames
    ahead, are the serial odometry's, each beside its own frame among the other events."""
    from types import SimpleNamespace

    from edge.loop.events import FrameEvent
    from edge.loop.replay import odometry_ahead

    serial, _ = steps
    vo = VisualOdometry(CameraIntrinsics.from_json(Intrinsics().to_json()), HEIGHT_M)
    events = []
    for t, jpeg, _, _ in drive:
        events += [SimpleNamespace(t=t, kind="gps"), FrameEvent(t, jpeg), SimpleNamespace(t=t + 0.05, kind="compass")]
    out = list(odometry_ahead(iter(events), SimpleNamespace(odometry=vo), depth=3))
    assert [ev for ev, _ in out] == events                   # every event, in order
    made = [job.result() for ev, job in out if isinstance(ev, FrameEvent)]
    assert all(job is None for ev, job in out if not isinstance(ev, FrameEvent))
    assert made[0] is None and len(made) == len(serial) + 1
    for a, b in zip(made[1:], serial):
        assert (a.t0, a.t1, a.motion.forward_m, a.motion.right_m, a.motion.yaw_rad, a.motion.points) == \
            (b.t0, b.t1, b.motion.forward_m, b.motion.right_m, b.motion.yaw_rad, b.motion.points)
        np.testing.assert_array_equal(a.motion.cov, b.motion.cov)


def test_replay_odometry_ahead_holds_back_little_and_stops_its_worker_when_closed(drive):
    """A stretch without frames is handed on within ``span_s`` of the stream, not held for
    frames that do not come; closing the generator early drops the steps not begun and ends
    the worker thread."""
    import threading
    from types import SimpleNamespace

    from edge.loop.events import FrameEvent
    from edge.loop.replay import odometry_ahead

    vo = VisualOdometry(CameraIntrinsics.from_json(Intrinsics().to_json()), HEIGHT_M)
    read = []

    def stream():
        for k in range(200):                                 # 10 s of compass, then the frames
            read.append(k)
            yield SimpleNamespace(t=0.05 * k, kind="compass")
        for t, jpeg, _, _ in drive:
            yield FrameEvent(10.0 + t, jpeg)

    gen = odometry_ahead(stream(), SimpleNamespace(odometry=vo), depth=4, span_s=1.0)
    first, job = next(gen)
    assert first.t == 0.0 and job is None
    assert len(read) <= 1.0 / 0.05 + 2                       # a second of the stream read ahead, no more
    for ev, job in gen:
        if isinstance(ev, FrameEvent):
            assert job.result() is None                      # the first frame: nothing to pair with
            break
    gen.close()
    assert not any(t.name.startswith("odometry") for t in threading.enumerate())
