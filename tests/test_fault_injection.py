"""Faults injected into the real ``edge run`` (issue 14, item 15): poison on its GPS line, a
receiver that stops, a compass that stops or freezes, a camera that stalls. The service must
stay up, keep its NMEA rate, never publish a fix far from the truth, and show each fault as a
health state. (The longer run: ``python scripts/fault_suite.py``.)"""

from __future__ import annotations

import pytest

from edge_tools.faults.inject import SCENARIOS, judge, poison_schedule
from edge_tools.faults.live import run_rig


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    from edge_tools.bench_service import make_clip

    work = tmp_path_factory.mktemp("clip")
    return make_clip(work, seconds=4.0)


@pytest.mark.parametrize("name", ["gps-poison", "gps-loss", "compass-dropout", "compass-frozen", "camera-stall"])
def test_edge_run_survives_and_reports_the_fault(name, clip, tmp_path):
    video, pose = clip
    sc = SCENARIOS[name]
    seconds = 24.0 if sc.poison else sc.seconds * 0.8
    result = run_rig(tmp_path, seconds, video=video, pose=pose,
                     poison=poison_schedule(seconds, start_s=5.0, every_s=1.5) if sc.poison else (),
                     compass_extra=sc.compass_extra, camera_loop=sc.camera_loop,
                     gps_stop_after_s=None if sc.gps_stop_after_s is None else 10.0)
    report = judge(sc, result, pose)
    assert not result.traceback, result.stderr[-2000:]
    assert result.alive_until_stop and result.exit_code == 0, result.stderr[-2000:]
    if sc.poison:
        assert len(result.poison_sent) >= 11, result.poison_sent     # every kind of poison was sent
    assert report["max_gap_s"] is not None and report["max_gap_s"] <= 2.0, report
    assert report["epochs_lost"] <= 0.05 * report["epochs_expected"], report
    assert report["fixes_far_from_truth"] == 0, report
    assert report["passed"], report
