"""Visual odometry alone against a simulated session's truth: how many frame pairs give a step,
why the others give none, and the speed error, optionally on every n-th frame only (a slower
camera on the same drive).

    .venv/bin/python scripts/probe_odometry.py SESSION.mcap [--stride 5] [--until 120] [--json]

The odometry is the loop's (``edge.odometry.visual`` with the shipped ``[odometry]`` settings,
``max_gap_s`` widened to the stride's frame gap).
A step's error is its speed against the truth's at the pair's midpoint, as ``edge replay``'s
report measures it. Exploratory: it reads the frames and the truth, not the loop.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("session")
    ap.add_argument("--stride", type=int, default=1, help="take every n-th frame (default 1: all)")
    ap.add_argument("--until", type=float, default=None, help="stop at this session time (s)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args()
    if args.stride < 1:
        print("probe_odometry: --stride must be 1 or more", file=sys.stderr)
        return 2

    from edge.intrinsics import stated_intrinsics
    from edge.lever_arm import session_camera_height_m
    from edge.session import channels
    from edge.session.reader import SessionError, SessionReader

    try:
        reader = SessionReader(args.session)
        truth = channels.truth(reader)
    except (OSError, SessionError, channels.MissingChannel) as exc:
        print(f"probe_odometry: {exc}", file=sys.stderr)
        return 2
    camera, height = stated_intrinsics(reader.metadata), session_camera_height_m(reader.metadata)
    if camera is None or height is None:
        print(f"probe_odometry: {args.session} states no camera intrinsics or height", file=sys.stderr)
        return 2
    try:
        return _probe(args, reader, truth, camera, height)
    except ValueError as exc:          # a height or frame the odometry refuses
        print(f"probe_odometry: {args.session}: {exc}", file=sys.stderr)
        return 2


def _probe(args, reader, truth, camera, height) -> int:
    from edge.loop.config import LoopConfig
    from edge.loop.playback import frame_events, session_start_ns
    from edge.odometry.visual import VisualOdometry
    from edge_tools.replay_report import error_stats

    o = LoopConfig().odometry
    frame_gap = 1.0 / float(reader.metadata.get("camera_hz") or 10.0)
    vo = VisualOdometry(camera, height, 0.0, max_features=o.max_features, min_points=o.min_points,
                        max_gap_s=max(o.max_gap_s, 1.1 * frame_gap * args.stride), max_rms_px=o.max_rms_px,
                        max_speed_mps=o.max_speed_mps)
    t0 = session_start_ns(reader)
    tt = (truth["t_ns"] - t0) / 1e9
    errors, sigmas, taken = [], [], 0
    wall = time.perf_counter()
    for k, ev in enumerate(frame_events(reader, t0)):
        if args.until is not None and ev.t > args.until:
            break
        if k % args.stride:
            continue
        taken += 1
        if taken % 200 == 0:
            print(f"  {taken} frames, t = {ev.t:.0f} s", file=sys.stderr, flush=True)
        step = vo.step(ev.frame, ev.t)
        if step is None:
            continue
        errors.append(step.speed_mps - float(np.interp(0.5 * (step.t0 + step.t1), tt, truth["speed_mps"])))
        sigmas.append(step.speed_sigma_mps)
    wall = time.perf_counter() - wall
    err = np.abs(np.array(errors))
    stats = error_stats(err)
    out = {"session": args.session, "stride": args.stride, "frames": taken, "pairs": max(taken - 1, 0),
           "steps": len(errors), "no_step": {k: v for k, v in sorted(vo.counts.items()) if k != "steps"},
           "speed_error_mps": None if not errors else {
               "median_abs": round(stats["median"], 4), "p95_abs": round(stats["p95"], 4),
               "rms": round(float(np.sqrt(np.mean(err ** 2))), 4), "over_0_3": int((err > 0.3).sum())},
           "fit_sigma_mps_median": None if not sigmas else round(float(np.median(sigmas)), 4),
           "ms_per_frame": round(1000.0 * wall / max(taken, 1), 1)}
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        s = out["speed_error_mps"]
        print(f"{out['steps']} steps of {out['pairs']} pairs; no step: {out['no_step']}")
        if s:
            print(f"speed error: median {s['median_abs']:.3f}, p95 {s['p95_abs']:.3f}, rms {s['rms']:.3f} m/s; "
                  f"{s['over_0_3']} over 0.3 m/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
