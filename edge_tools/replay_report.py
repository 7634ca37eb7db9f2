"""The replay report: GPS alone, each vision method alone and the fused output against the
truth; time in each health state; degradation detection against the labelled spans; the NIS
statistics of each sensor; latency (modelled, as applied, and measured on this machine).

Errors: horizontal metres in the vision suite's ENU frame; headings absolute degrees against
the true heading (GPS's is its course over ground, while moving). A labelled GPS span counts
as detected when the monitor is out of ``ok`` at some moment of it (already, or by a transition);
its delay runs from the span's onset to that moment. A false alarm is a move from ``ok`` to
anything worse outside every labelled span (and the ``grace_s`` after it, while the monitor
recovers).

A session without a truth channel (a real drive) is reported against the GPS as it was read
(``reference: gps``; every "error" is then the disagreement with a receiver that has errors of
its own), or against nothing where it has no GPS either (``reference: none``): never a refusal
after the work is done.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from edge.geodesy import Datum, geodetic_to_local, local_to_geodetic
from edge.loop.playback import session_start_ns
from edge.loop.replay import ReplayRun
from edge.session.channels import MissingChannel, labels, truth
from edge.session.reader import SessionReader

# the report's keys that depend on the machine and its load, not on the session and the code
WALL_KEYS = ("wall_s", "realtime_factor", "latency_measured_ms")

STATE_COLORS = {"ok": None, "suspect": "#ffe08a", "degraded": "#ffb0a0", "lost": "#c8c8c8"}
FLAG_WITHIN_S = 2.0


def error_stats(values) -> dict:
    v = np.asarray([x for x in values if np.isfinite(x)], float)
    if not len(v):
        return {"mean": None, "median": None, "p95": None, "max": None, "n": 0}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "max": float(v.max()), "n": len(v)}


class Truth:
    """The session's true track, as functions of time, in the loop's frame."""

    kind = "truth"

    def __init__(self, reader: SessionReader, datum: Datum):
        tr = truth(reader)
        self.t = (tr["t_ns"] - session_start_ns(reader)) / 1e9
        e, n = tr["east_m"], tr["north_m"]
        sd = reader.metadata.get("datum")
        if sd and Datum(**sd) != datum:
            lat, lon = local_to_geodetic(e, n, Datum(**sd))
            e, n = geodetic_to_local(lat, lon, datum)
        self.e, self.n = np.asarray(e, float), np.asarray(n, float)
        self.h = np.unwrap(np.radians(tr["heading_true_deg"]))
        self.speed = tr["speed_mps"]

    def errors(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t, position error m, heading error deg) of track points or fused states (anything with
        ``t``, ``east_m``, ``north_m``, ``heading_deg``); nan headings give nan errors."""
        a = np.array([(p.t, p.east_m, p.north_m, p.heading_deg) for p in points], float).reshape(-1, 4)
        te, tn = np.interp(a[:, 0], self.t, self.e), np.interp(a[:, 0], self.t, self.n)
        th = np.degrees(np.interp(a[:, 0], self.t, self.h))
        d = np.hypot(a[:, 1] - te, a[:, 2] - tn)
        h = np.abs((a[:, 3] - th + 180.0) % 360.0 - 180.0)
        return a[:, 0], d, h


class GpsReference:
    """The GPS track as the reference where a session has no truth: positions interpolated
    between fixes (nan more than ``MAX_GAP_S`` from any fix), headings from the course over
    ground while moving (nan elsewhere)."""

    kind = "gps"
    MAX_GAP_S = 1.5

    def __init__(self, points):
        self.t = np.array([p.t for p in points], float)
        self.e = np.array([p.east_m for p in points], float)
        self.n = np.array([p.north_m for p in points], float)
        course = np.array([p.heading_deg for p in points], float)
        ok = np.isfinite(course)
        self.t_h = self.t[ok]
        self.h = np.unwrap(np.radians(course[ok])) if ok.any() else np.zeros(0)

    @staticmethod
    def _near(t, samples, gap) -> np.ndarray:
        if not len(samples):
            return np.zeros(len(t), bool)
        i = np.clip(np.searchsorted(samples, t), 1, max(len(samples) - 1, 1))
        lo, hi = samples[np.maximum(i - 1, 0)], samples[np.minimum(i, len(samples) - 1)]
        return np.minimum(np.abs(t - lo), np.abs(t - hi)) <= gap

    def errors(self, points):
        a = np.array([(p.t, p.east_m, p.north_m, p.heading_deg) for p in points], float).reshape(-1, 4)
        d = np.hypot(a[:, 1] - np.interp(a[:, 0], self.t, self.e), a[:, 2] - np.interp(a[:, 0], self.t, self.n))
        d[~self._near(a[:, 0], self.t, self.MAX_GAP_S)] = np.nan
        if len(self.h):
            th = np.degrees(np.interp(a[:, 0], self.t_h, self.h))
            h = np.abs((a[:, 3] - th + 180.0) % 360.0 - 180.0)
            h[~self._near(a[:, 0], self.t_h, self.MAX_GAP_S)] = np.nan
        else:
            h = np.full(len(a), np.nan)
        return a[:, 0], d, h


class NoReference:
    """Neither truth nor GPS: no errors, only what the loop did."""

    kind = "none"
    t = e = n = np.zeros(0)

    def errors(self, points):
        a = np.array([p.t for p in points], float)
        return a, np.full(len(a), np.nan), np.full(len(a), np.nan)


REFERENCE_NOTES = {
    "truth": "errors against the session's truth",
    "gps": "no truth channel: errors are against the GPS as read (its own error included): read them as agreement",
    "none": "no truth channel and no GPS fix: no errors, only what the loop did",
}


def reference(run: ReplayRun):
    """The session's reference in the loop's frame (its truth, else its GPS, else none) and its
    labelled GPS spans, read once per run (the report and the plots share them)."""
    if run.reference is None:
        reader = SessionReader(run.session)
        try:
            ref = Truth(reader, run.datum)
        except MissingChannel:                   # a real drive: no truth channel
            ref = GpsReference(run.trace.gps) if len(run.trace.gps) >= 2 else NoReference()
        run.reference = (ref, [s for s in labels(reader) if s.get("sensor") == "gps"])
    return run.reference


def _track(truth: Truth, points) -> dict:
    t, d, h = truth.errors(points)
    return {"position_error_m": error_stats(d), "heading_error_deg": error_stats(h)}


def state_timeline(events, sensor: str, initial: str) -> list[tuple[float, str]]:
    out = [(-math.inf, initial)]
    for ev in events:
        if ev.sensor == sensor:
            out.append((ev.t, ev.new))
    return out


def state_at(timeline, t: float) -> str:
    state = timeline[0][1]
    for tt, s in timeline:
        if tt <= t:
            state = s
        else:
            break
    return state


def degradation(run: ReplayRun, spans: list[dict], grace_s: float | None = None) -> dict:
    grace = run.config.health.recover_s + 5.0 if grace_s is None else grace_s
    timeline = state_timeline(run.loop.events, "gps", "lost")
    per_span, delays = [], []
    for s in spans:
        start, end = float(s["start_s"]), float(s["end_s"])
        already = state_at(timeline, start) != "ok"      # still flagged from before (counted apart)
        flagged = start if already else None
        if flagged is None:
            for tt, st in timeline[1:]:
                if start <= tt <= end and st != "ok":
                    flagged = tt
                    break
        size = math.hypot(*s["offset_en"]) if s.get("kind") == "multipath" and s.get("offset_en") else None
        entry = {"kind": s.get("kind"), "start_s": start, "end_s": end, "revealed": s.get("revealed"),
                 "size_m": size, "flagged_s": flagged, "delay_s": None if flagged is None else flagged - start,
                 "already_flagged_at_onset": already}
        if flagged is not None:
            delays.append(flagged - start)
        per_span.append(entry)
    windows = [(float(s["start_s"]) - 1.0, float(s["end_s"]) + grace) for s in spans]
    false_alarms = []
    prev = "lost"
    for ev in run.loop.events:
        if ev.sensor != "gps":
            continue
        if prev == "ok" and ev.new != "ok" and not any(a <= ev.t <= b for a, b in windows):
            false_alarms.append({"t": ev.t, "new": ev.new, "reason": ev.reason})
        prev = ev.new
    duration = run.trace.duration_s
    covered, end = 0.0, 0.0                  # the union of the windows inside the session
    for a, b in sorted((max(a, 0.0), min(b, duration)) for a, b in windows):
        if b <= a:
            continue
        covered += max(b - max(a, end), 0.0)
        end = max(end, b)
    clear_s = max(duration - covered, 0.0)
    big = [p for p in per_span if p["size_m"] is not None and p["size_m"] > 10.0]
    return {
        "spans": len(spans), "detected": sum(p["flagged_s"] is not None for p in per_span),
        "missed": sum(p["flagged_s"] is None for p in per_span),
        "false_alarms": len(false_alarms),
        "false_alarms_per_hour": len(false_alarms) / (clear_s / 3600.0) if clear_s > 0 else None,
        "clear_time_s": clear_s,
        "mean_delay_s": float(np.mean(delays)) if delays else None,
        "max_delay_s": float(np.max(delays)) if delays else None,
        "already_flagged_at_onset": sum(p["already_flagged_at_onset"] for p in per_span),
        "jumps_over_10m": len(big),
        "jumps_over_10m_flagged_within_2s": sum(p["delay_s"] is not None and p["delay_s"] <= FLAG_WITHIN_S
                                                for p in big),
        "per_span": per_span, "false_alarm_events": false_alarms,
    }


def time_in_states(run: ReplayRun) -> dict:
    period = 1.0 / run.config.output.rate_hz
    out = {"gps": {}, "compass": {}, "camera": {}, "mode": {}}
    for s in run.trace.fused:
        for key, value in (("gps", s.gps_state), ("compass", s.compass_state), ("camera", s.camera_state),
                           ("mode", s.mode)):
            out[key][value] = out[key].get(value, 0.0) + period
    return out


def build_report(run: ReplayRun) -> dict:
    tr, spans = reference(run)
    fused = [s for s in run.trace.fused if s.initialised]
    gps_points = run.trace.gps
    moving = [p for p in gps_points if np.isfinite(p.heading_deg)]
    if tr.kind == "gps":                     # the GPS against itself says nothing
        gps = {"position_error_m": error_stats([]), "heading_error_deg": error_stats([])}
    else:
        gps = {"position_error_m": error_stats(tr.errors(gps_points)[1]),
               "heading_error_deg": error_stats(tr.errors(moving)[2]) if moving else error_stats([])}
    gps["stated_sigma_m"] = error_stats([p.sigma_m for p in gps_points])
    gps["fixes"] = len(gps_points)
    wall = run.trace.wall_s
    latency = run.vision.scheduler.report()
    lat = np.asarray(run.trace.latencies, float)
    latency["total"] = error_stats(1e3 * lat) if len(lat) else error_stats([])
    latency["mode"] = run.latency
    t_f, d_f, h_f = tr.errors(fused) if fused else (np.zeros(0),) * 3
    inside = np.zeros(len(t_f), bool)
    for s in spans:
        inside |= (t_f >= s["start_s"]) & (t_f < s["end_s"])
    return {
        "session": run.session, "scenario": run.metadata.get("scenario"), "seed": run.metadata.get("seed"),
        "reference": tr.kind, "reference_note": REFERENCE_NOTES[tr.kind],
        "duration_s": run.trace.duration_s, "wall_s": wall,
        "realtime_factor": run.trace.duration_s / wall if wall > 0 else None,
        "fused": _track(tr, fused),
        "fused_during_gps_degradation": {"position_error_m": error_stats(d_f[inside]),
                                         "heading_error_deg": error_stats(h_f[inside]),
                                         "seconds": float(inside.sum() / run.config.output.rate_hz)},
        "gps": gps,
        "vision": {m: _track(tr, points) for m, points in sorted(run.trace.vision.items())},
        "fused_vision_method": " > ".join(run.config.vision.fuse_order),
        "nis": run.loop.nis_report(),
        "degradation": degradation(run, spans),
        "time_in_state_s": time_in_states(run),
        "health_events": [e.to_json() for e in run.loop.events],
        "latency_ms": latency,
        "latency_measured_ms": run.vision.measured_report(),
        "map": _map_summary(run),
        "vision_fused": _vision_fused(run, tr),
        "odometry": _odometry(run, tr),
        "frames": {"camera": run.trace.frames, "processed": run.trace.frames_taken,
                   "asleep_off_map": run.trace.frames_off_map,
                   "vision_rate_hz": run.trace.frames_taken / run.trace.duration_s if run.trace.duration_s else None},
        "counts": {"loop": dict(sorted(run.loop.counts.items())), "filter": dict(sorted(run.loop.filter.counts.items()))},
        "compass_learning": run.loop.learning.summary() if run.loop.learning is not None else None,
        "compass_bias": _compass_bias(run.loop.filter),
        "compass_motor_probe": run.loop.motor_probe.summary(),
        "receiver": run.config.gps.receiver,
        "gps_model_scale": {"final": run.loop.filter.gps_scale, **run.loop.gps_scale_seen},
        "nmea_out": run.emitter_stats,
        "gps_input": _gps_input(run),
        "session_integrity": SessionReader(run.session, quiet=True).integrity.to_json(),
    }


def _odometry(run: ReplayRun, tr) -> dict:
    """Visual odometry: whether it ran (and why not), its steps, why frames gave none, and (against
    the truth) the speed's error and how it compares with the stated sigma."""
    steps = np.array(run.trace.odometry, float).reshape(-1, 3)
    odo = run.runtime.odometry
    counts = dict(sorted(odo.counts.items())) if odo is not None else {}
    if not len(steps) and odo is None:
        off = run.loop.counts.get("odometry_off")
        why = ("its frames' size is not the intrinsics'" if off else "odometry.enabled = false"
               if not run.config.odometry.enabled else "camera.height_m not known (the session does not say)")
        return {"on": False, "why": why}
    out = {"on": odo is not None, "camera_height_m": run.config.camera.height_m, "steps": len(steps),
           "no_step": {k: v for k, v in counts.items() if k != "steps"},
           "from_seeds": odo.seeded_steps if odo is not None else None,
           "rate_hz": len(steps) / run.trace.duration_s if run.trace.duration_s else None,
           "stated_sigma_mps": error_stats(steps[:, 2])}
    if tr.kind == "truth" and len(steps):
        err = steps[:, 1] - np.interp(steps[:, 0], tr.t, tr.speed)
        out["speed_error_mps"] = {**error_stats(np.abs(err)), "bias": float(np.median(err)),
                                  "rms": float(np.sqrt(np.mean(err ** 2))),
                                  "rms_over_sigma": float(np.sqrt(np.mean((err / steps[:, 2]) ** 2)))}
    return out


def _compass_bias(f) -> dict | None:
    """The filter's estimate of the compass's wandering error at the end (deg; compass = true + it)."""
    if not f.initialised:
        return None
    st = f.state_at(f.t)
    return {"deg": round(st.compass_bias_deg, 3), "sigma_deg": round(st.compass_bias_sigma_deg, 3)}


WRONG_PLACE_M = 10.0


def _gps_input(run: ReplayRun) -> dict:
    """What the GPS stream held that the loop refused: sentences by reason (malformed ones named
    by field, e.g. ``GGA.quality:out_of_range``) and claimed fixes the adapter found unusable."""
    nmea = run.trace.nmea_in
    out = nmea.stats.to_json() if nmea is not None else {}
    out["fixes_refused"] = dict(sorted(run.loop.gps.refused.items()))
    return out


def _vision_fused(run: ReplayRun, tr) -> dict:
    """The vision fixes the filter took (accepted updates), against the reference: how far off
    they were, and how many were a wrong place (over ``WRONG_PLACE_M``)."""
    accepted = {round(r.t, 6) for r in run.loop.nis.get("vision", []) if r.accepted}
    points = []
    for method in run.config.vision.fuse_order:
        points += [p for p in run.trace.vision.get(method, []) if round(p.t, 6) in accepted]
    d = tr.errors(points)[1] if points else np.zeros(0)
    return {"n": len(points), "position_error_m": error_stats(d),
            "wrong_place": int(np.sum(d > WRONG_PLACE_M)), "wrong_place_threshold_m": WRONG_PLACE_M}


def _map_summary(run: ReplayRun) -> dict:
    suite = run.vision.suite
    c = run.loop.counts
    return {"name": suite.map.name if suite.map is not None else f"{suite.file.name} (the models' own street)",
            "models_left_out": suite.place_bound_left_out,
            "structure": "used" if suite.structure is not None else f"left out: {suite.structure_left_out}",
            "vision_fixes": c.get("vision_fixes", 0),
            "refused_off_map": c.get("vision_refused_off_map", 0),
            "refused_weak_evidence": c.get("vision_refused_weak_evidence", 0),
            "refused_fix_off_map": c.get("vision_refused_fix_off_map", 0),
            "placements_overruled_by_gps": c.get("vision_placement_overruled", 0),
            "fused": sum(r.accepted for r in run.loop.nis.get("vision", [])),
            "initialised_by_vision": c.get("initialised_by_vision", 0)}


def without_wall_times(report: dict) -> dict:
    """The report less what depends on the machine and its load (:data:`WALL_KEYS`)."""
    return {k: v for k, v in report.items() if k not in WALL_KEYS}


def _fmt(v, digits=2):
    return "-" if v is None else f"{v:.{digits}f}"


def comparison_table(report: dict) -> str:
    rows = [("GPS alone", report["gps"])] + [(f"vision: {m}", v) for m, v in report["vision"].items()] + \
           [("fused", report["fused"])]
    head = f"{'track':<22}{'mean m':>9}{'median':>9}{'p95':>9}{'max':>9}   {'mean deg':>9}{'median':>8}{'p95':>8}{'max':>8}"
    lines = [f"reference: {report.get('reference', 'truth')} ({report.get('reference_note', '')})", head,
             "-" * len(head)]
    integrity = report.get("session_integrity")
    if integrity and integrity["state"] != "intact":      # what the replay could not see, first
        lines.insert(0, f"session {integrity['summary']}")
    for name, r in rows:
        p, h = r["position_error_m"], r["heading_error_deg"]
        lines.append(f"{name:<22}{_fmt(p['mean']):>9}{_fmt(p['median']):>9}{_fmt(p['p95']):>9}{_fmt(p['max']):>9}   "
                     f"{_fmt(h['mean']):>9}{_fmt(h['median']):>8}{_fmt(h['p95']):>8}{_fmt(h['max'], 1):>8}")
    d = report["degradation"]
    dd = report["fused_during_gps_degradation"]
    if dd["position_error_m"]["n"]:
        p = dd["position_error_m"]
        lines.append(f"{'fused, GPS degraded':<22}{_fmt(p['mean']):>9}{_fmt(p['median']):>9}{_fmt(p['p95']):>9}"
                     f"{_fmt(p['max']):>9}   over the {dd['seconds']:.0f} s of labelled GPS spans")
    lines += ["", f"GPS degradation: {d['detected']}/{d['spans']} labelled spans flagged, {d['missed']} missed, "
                  f"mean delay {_fmt(d['mean_delay_s'])} s (max {_fmt(d['max_delay_s'])} s); jumps over 10 m flagged "
                  f"within 2 s: {d['jumps_over_10m_flagged_within_2s']}/{d['jumps_over_10m']}; false alarms "
                  f"{d['false_alarms']} in {d['clear_time_s'] / 60:.1f} min outside the spans"]
    ts = report["time_in_state_s"]
    lines.append("time in GPS states: " + ", ".join(f"{k} {v:.0f} s" for k, v in sorted(ts["gps"].items())) +
                 "; fix from: " + ", ".join(f"{k} {v:.0f} s" for k, v in sorted(ts["mode"].items())))
    nis = report.get("nis", {})
    if nis:
        lines.append("NIS (mean / dof, inside the gate): " + ", ".join(
            f"{k} {v['mean_nis']:.2f}/{v['dof']} {100 * v['inside_gate']:.0f} %" for k, v in nis.items()))
    cl = report.get("compass_learning")
    if cl:
        lines.append(f"compass learned against GPS course ({report.get('receiver', '-')} preset): {cl['samples']} pairs; "
                     f"offset {cl['offset_deg']:.1f} deg, once-per-turn {cl['hard_iron_deg']:.1f} deg, motors "
                     f"{cl['motor_deg_at_1_5_mps']:.1f} deg at 1.5 m/s, residual {cl['residual_sigma_deg'] or 0:.1f} deg")
    mp = report.get("compass_motor_probe")
    if mp and mp["stops"]:
        lines.append(f"compass at the robot's stops: {mp['stops']} stops, motors {mp['motor_deg_at_1_5_mps']:+.1f} deg "
                     f"at 1.5 m/s (+- {mp['sigma_deg_at_1_5_mps'] if mp['sigma_deg_at_1_5_mps'] is not None else '-'})")
    gs = report.get("gps_model_scale")
    if gs and gs["max"] > 1.0:
        lines.append(f"GPS noisier than the {report.get('receiver', '-')} preset: its variance in the filter x"
                     f"{gs['final']:.2f} at the end (at most x{gs['max']:.2f}; scaled for {gs['seconds_scaled']:.0f} s)")
    cb = report.get("compass_bias")
    if cb:
        lines.append(f"the filter's compass bias at the end: {cb['deg']:+.1f} +- {cb['sigma_deg']:.1f} deg")
    mp = report.get("map")
    if mp:
        lines.append(f"map: {mp['name']}; vision fixes {mp['vision_fixes']}, fused {mp['fused']}; refused: off the map "
                     f"{mp['refused_off_map']}, weak evidence {mp['refused_weak_evidence']}, fix off the map "
                     f"{mp['refused_fix_off_map']}; frames asleep off the map {report['frames']['asleep_off_map']}"
                     + (f"; GPS overruled vision's placement {mp['placements_overruled_by_gps']} times"
                        if mp['placements_overruled_by_gps'] else ""))
    gi = report.get("gps_input") or {}
    refused = {**gi.get("malformed_by_reason", {}), **{f"fix:{k}": v for k, v in gi.get("fixes_refused", {}).items()}}
    other = {k: v for k, v in gi.get("rejected", {}).items() if k != "malformed"}
    if refused or other:
        lines.append("GPS input refused: " + ", ".join(f"{k} {v}" for k, v in sorted({**other, **refused}.items())))
    lat = report["latency_ms"]
    stages = ", ".join(f"{s} {v['median_ms']:.1f}" for s, v in report["latency_measured_ms"].items())
    lines.append(f"vision: {report['frames']['processed']} of {report['frames']['camera']} frames "
                 f"({_fmt(report['frames']['vision_rate_hz'], 1)} Hz), latency {lat['mode']}; measured median ms "
                 f"per stage: {stages}; {lat['deadline_misses']} deadline misses")
    lines.append(f"replay: {report['duration_s']:.0f} s of session in {report['wall_s']:.1f} s, "
                 f"{_fmt(report['realtime_factor'], 1)}x real time")
    return "\n".join(lines)


def write_plots(run: ReplayRun, report: dict, out_dir: str | Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tr, spans = reference(run)
    fused = [s for s in run.trace.fused if s.initialised]
    gps = run.trace.gps
    method = run.config.vision.fuse
    vis = run.trace.vision.get(method, [])
    files = []
    title = f"{report.get('scenario') or 'session'} (seed {report.get('seed')})"

    fig, ax = plt.subplots(figsize=(8, 7))
    if tr.kind == "truth":
        ax.plot(tr.e, tr.n, "k-", lw=2, label="truth")
    ax.plot([p.east_m for p in gps], [p.north_m for p in gps], ".", color="tab:red", ms=4, label="GPS")
    ax.plot([p.east_m for p in vis], [p.north_m for p in vis], "x", color="tab:green", ms=3, alpha=0.6,
            label=f"vision ({method})")
    ax.plot([s.east_m for s in fused], [s.north_m for s in fused], "-", color="tab:blue", lw=1, label="fused")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"tracks, {title}")
    ax.legend()
    files.append(out_dir / "replay-map.png")
    fig.savefig(files[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)

    fig, (ax, axh) = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    timeline = state_timeline(run.loop.events, "gps", "lost")
    end = report["duration_s"]
    for (t0, st), (t1, _) in zip(timeline, timeline[1:] + [(end, "")]):
        color = STATE_COLORS.get(st)
        if color:
            for a in (ax, axh):
                a.axvspan(max(t0, 0.0), t1, color=color, lw=0)
    for s in spans:
        ax.axvspan(s["start_s"], s["end_s"], ymin=0.94, ymax=1.0, color="tab:purple", lw=0)
    tg, dg, _ = tr.errors(run.trace.gps)
    ax.plot(tg, dg, ".", color="tab:red", ms=4, label="GPS")
    if len(vis):
        tv, dv, hv = tr.errors(vis)
        ax.plot(tv, dv, "x", color="tab:green", ms=3, alpha=0.5, label=f"vision ({method})")
    tf, df, hf = tr.errors(fused)
    ax.plot(tf, df, "-", color="tab:blue", lw=1.2, label="fused")
    ax.set_ylabel("position error (m)" if tr.kind == "truth" else f"distance from the {tr.kind} (m)")
    ax.set_yscale("symlog", linthresh=2.0)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"error over time, {title}; shading: GPS suspect (yellow), degraded (red), lost (grey); "
                 "purple bar: labelled span", fontsize=9)
    axh.plot(tf, hf, "-", color="tab:blue", lw=1)
    axh.set_ylabel("heading error (deg)")
    axh.set_xlabel("time (s)")
    files.append(out_dir / "replay-error.png")
    fig.savefig(files[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4.5))
    tracks = ([("GPS", dg, "tab:red")] if tr.kind == "truth" else []) + [("fused", df, "tab:blue")]
    for m, points in sorted(run.trace.vision.items()):
        tracks.append((f"vision {m}", tr.errors(points)[1], None))
    for name, d, color in tracks:
        d = np.sort(d[np.isfinite(d)])
        if len(d):
            ax.plot(d, np.arange(1, len(d) + 1) / len(d), label=name, color=color)
    ax.set_xscale("log")
    ax.set_xlabel("position error (m)")
    ax.set_ylabel("fraction")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"error CDF, {title}")
    files.append(out_dir / "replay-cdf.png")
    fig.savefig(files[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)
    return files


def save_report(report: dict, out_dir: str | Path) -> Path:
    path = Path(out_dir) / "replay.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=1, default=float))
    return path
