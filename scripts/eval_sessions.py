"""Measure the simulated sessions against the issue's figures (README, issue 3).

    .venv/bin/python scripts/eval_sessions.py [--minutes 10] [--out out/eval-sessions]

For each scenario, a session of ``--minutes`` (without camera: the sensors are what is
measured) is generated and read back the way the robot would read it: the NMEA bytes
through the project's reader, the compass counts through the HMC5883L emulator and
driver. Reported: GPS horizontal error against the truth (mean, in and out of the
labelled spans), spans with errors above 15 m and whether HDOP showed them, compass
heading error. Then one 60 s session with its camera is generated and timed. A plot of
GPS error over time with the labelled spans shaded goes to --out.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from edge.session.channels import labels  # noqa: E402
from edge_tools.session.evaluate import compass_against_truth, gps_against_truth  # noqa: E402
from edge.session.reader import SessionReader  # noqa: E402
from sim.session import SCENARIOS, generate_session  # noqa: E402


def gps_errors(reader: SessionReader):
    track = gps_against_truth(reader)
    return track.t_s, track.error_m, track.hdop


def compass_error(reader: SessionReader) -> float:
    return float(compass_against_truth(reader)[1].mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--out", default="out/eval-sessions")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    fig, axes = plt.subplots(len(SCENARIOS), 1, figsize=(11, 2.2 * len(SCENARIOS)), sharex=True)
    for ax, scenario in zip(axes, SCENARIOS, strict=True):
        print(f"{scenario}: generating {args.minutes:g} min ...", flush=True)
        path = out / f"{scenario}.mcap"
        generate_session(path, scenario, args.minutes * 60, args.seed, progress=None, camera=False)
        reader = SessionReader(path)
        t, err, hdop = gps_errors(reader)
        spans = labels(reader)
        gps_spans = [s for s in spans if s["sensor"] == "gps"]
        inside = np.zeros(len(t), bool)
        for s in gps_spans:
            inside |= (t >= s["start_s"]) & (t < s["end_s"])
        big = [s for s in gps_spans if np.any(err[(t >= s["start_s"]) & (t < s["end_s"])] > 15)]
        hidden_big = [s for s in big if np.any((err > 15) & (hdop < 2) & (t >= s["start_s"]) & (t < s["end_s"]))]
        r = {
            "gps_epochs_with_fix": int(len(t)),
            "gps_mean_error_m": float(err.mean()) if len(err) else None,
            "gps_mean_error_outside_spans_m": float(err[~inside].mean()) if np.any(~inside) else None,
            "gps_max_error_m": float(err.max()) if len(err) else None,
            "gps_spans": len(gps_spans),
            "spans_above_15_m": len(big),
            "spans_above_15_m_with_hdop_below_2": len(hidden_big),
            "compass_spans": sum(s["sensor"] == "compass" for s in spans),
            "compass_mean_error_deg": compass_error(reader),
        }
        results[scenario] = r
        print("  " + json.dumps(r), flush=True)
        ax.plot(t, err, lw=0.8)
        for s in spans:
            ax.axvspan(s["start_s"], s["end_s"], color="tab:red" if s["sensor"] == "gps" else "tab:purple", alpha=0.2)
        ax.set_ylabel("GPS err (m)")
        ax.set_title(f"{scenario}: mean {r['gps_mean_error_m']:.1f} m, compass {r['compass_mean_error_deg']:.2f} deg",
                     fontsize=9)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s); shaded: labelled GPS (red) and compass (purple) degradation")
    fig.tight_layout()
    fig.savefig(out / "gps-error.png", dpi=110)
    print("60 s session with camera ...", flush=True)
    started = time.monotonic()
    summary = generate_session(out / "clear-60s.mcap", "clear", 60.0, args.seed, progress=None)
    info = SessionReader(out / "clear-60s.mcap").info()
    results["session_60s"] = {"seconds": round(time.monotonic() - started, 1), "frames": summary["frames"],
                              "camera_hz": info["channels"]["/camera/image"]["rate_hz"],
                              "bytes": (out / "clear-60s.mcap").stat().st_size}
    print("  " + json.dumps(results["session_60s"]), flush=True)
    (out / "eval-sessions.json").write_text(json.dumps(results, indent=2) + "\n")
    print(f"-> {out / 'eval-sessions.json'}, {out / 'gps-error.png'}")


if __name__ == "__main__":
    main()
