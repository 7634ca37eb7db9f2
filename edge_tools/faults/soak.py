"""A soak of ``edge run``: the :mod:`.live` rig for a long time (30 minutes by default), sampling
the service's resident memory, descriptors and threads, and counting the NMEA epochs it sent
against those its rate promises.

Growth is judged on the second half of the run (the first minutes hold the models' and
allocator's warm-up): a leak shows as a slope there.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from .live import offset_m, run_rig


def slope_per_hour(t_s, values) -> float:
    """Least-squares slope of ``values`` over time, per hour (0 with fewer than 3 samples)."""
    t = np.asarray(t_s, float)
    v = np.asarray(values, float)
    if t.size < 3 or np.ptp(t) <= 0:
        return 0.0
    return float(np.polyfit(t, v, 1)[0] * 3600.0)


def soak(seconds: float = 1800.0, workdir: str | None = None, models: str = "models", progress=print) -> dict:
    from ..bench_service import make_clip

    work = Path(workdir or tempfile.mkdtemp(prefix="edge-soak-"))
    work.mkdir(parents=True, exist_ok=True)
    progress(f"soak in {work}: rendering a camera clip")
    video, pose = make_clip(work, seconds=6.0)
    progress(f"edge run for {seconds:g} s")
    r = run_rig(work / "run", seconds, video=video, pose=pose, models=models, sample_every_s=10.0,
                progress=progress)
    half = [s for s in r.samples if s.t_s >= seconds / 2]
    gaps = r.gaps_s()
    expected = r.epochs_expected()
    far = sum(1 for _, f in r.fixes if f.has_fix and offset_m(f, pose) > 50.0)
    return {
        "seconds": round(r.seconds, 1), "epochs_read": len(r.fixes), "epochs_expected": expected,
        "epochs_lost": max(expected - len(r.fixes), 0), "max_gap_s": round(max(gaps), 3) if gaps else None,
        "fixes_far_from_truth": far,
        "rss_mib_first": round(r.samples[0].rss_kib / 1024, 1) if r.samples else None,
        "rss_mib_last": round(r.samples[-1].rss_kib / 1024, 1) if r.samples else None,
        "rss_mib_max": round(max(s.rss_kib for s in r.samples) / 1024, 1) if r.samples else None,
        "rss_mib_per_hour_second_half": round(slope_per_hour([s.t_s for s in half],
                                                             [s.rss_kib / 1024 for s in half]), 2),
        "fds": sorted({s.fds for s in r.samples}), "threads": sorted({s.threads for s in r.samples}),
        "exit_code": r.exit_code, "alive_until_stop": r.alive_until_stop, "stop_s": round(r.stop_s, 2),
        "traceback": r.traceback, "health": sorted({f"{h.get('sensor')}:{h.get('new')}" for h in r.health}),
        "samples": [[round(s.t_s, 1), s.rss_kib, s.fds, s.threads] for s in r.samples],
    }
