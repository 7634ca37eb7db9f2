"""Measure the hardware boundary's figures (README, issue 2).

    .venv/bin/python scripts/bench_boundary.py [--cycles 5] [--json OUT]

1. NMEA reader: every real log in ../shared/data/nmea (sentences, rejections, MB/s).
2. Unplug: a GPS on a pseudo-terminal vanishes for 1.5 s and returns; seconds until the
   serial reader delivers its sentences again (requirement: < 2 s).
3. Epoch timing: ``NmeaEmitter`` at 10 Hz on a pseudo-terminal; the largest gap between
   the arrival of an epoch's GGA and RMC (requirement: <= 150 ms).
4. Compass: set-2 recordings through the HMC5883L emulator and driver after a full-sphere
   calibration (requirement: unmoved std < 1 degree; a pan swings).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import tempfile
import threading
import time
from pathlib import Path

from edge.compass.calibration import fit_calibration
from edge.compass.replay import replay_recording
from edge_tools.paths import shared_data_dir
from firmware_bridge.compass.recording import load_counts_csv
from firmware_bridge.gps_serial import GpsSerialConfig, SerialGpsReader
from firmware_bridge.nmea.fix import GpsFix
from firmware_bridge.nmea.reader import read_nmea_file
from firmware_bridge.nmea.sentences import GGA, RMC
from firmware_bridge.nmea_out.emitter import NmeaEmitter, line_budget
from firmware_bridge.nmea_out.sinks import PtySink


def fix_at(utc: dt.datetime) -> GpsFix:
    return GpsFix(utc=utc, lat_deg=35.71, lon_deg=139.52, alt_msl_m=55.0, quality=1, satellites=9,
                  hdop=0.9, speed_mps=1.2, course_deg=90.0, heading_deg=90.0)


def bench_reader(data: Path) -> dict:
    logs = sorted((data / "nmea").glob("*/*.log"))
    total = {"logs": len(logs), "bytes": 0, "sentences": 0, "valid": 0, "rejected": 0, "seconds": 0.0}
    for path in logs:
        start = time.perf_counter()
        log = read_nmea_file(path)
        total["seconds"] += time.perf_counter() - start
        total["bytes"] += path.stat().st_size
        total["sentences"] += log.stats.sentences
        total["valid"] += log.stats.valid
        total["rejected"] += sum(log.stats.rejected.values())
    total["mb_per_s"] = total["bytes"] / total["seconds"] / 1e6
    return total


def bench_unplug(cycles: int) -> dict:
    link = Path(tempfile.mkdtemp()) / "gps"
    sink = PtySink(link)
    emitter = NmeaEmitter([sink], rate_hz=10.0)
    stop_emit, stop_read = threading.Event(), threading.Event()
    emit_thread = threading.Thread(target=emitter.run, args=(fix_at, stop_emit), daemon=True)
    emit_thread.start()
    reader = SerialGpsReader(GpsSerialConfig(str(link)))
    arrivals: list[float] = []

    def read():
        for _ in reader.sentences(stop_read):
            arrivals.append(time.monotonic())

    read_thread = threading.Thread(target=read, daemon=True)
    read_thread.start()
    time.sleep(1.0)
    delays = []
    for _ in range(cycles):
        emitter.sinks = []
        sink.close(drain_s=0)
        time.sleep(1.5)
        sink = PtySink(link)
        back = time.monotonic()
        emitter.sinks = [sink]
        time.sleep(2.5)
        after = [t for t in arrivals if t > back]
        delays.append(after[0] - back if after else float("inf"))
    stop_emit.set()
    stop_read.set()
    emit_thread.join(2)
    read_thread.join(2)
    emitter.close()
    return {"cycles": cycles, "max_s": max(delays), "mean_s": sum(delays) / len(delays)}


def bench_epoch_gap(seconds: float = 5.0) -> dict:
    link = Path(tempfile.mkdtemp()) / "gps"
    sink = PtySink(link)
    emitter = NmeaEmitter([sink], rate_hz=10.0)
    reader = SerialGpsReader(GpsSerialConfig(str(link), baud=9600))
    stop = threading.Event()
    got = []
    thread = threading.Thread(target=lambda: got.extend(reader.sentences(stop)), daemon=True)
    thread.start()
    while reader.stats.state != "connected":
        time.sleep(0.01)
    emitter.run(fix_at, threading.Event(), duration_s=seconds)
    time.sleep(0.3)
    stop.set()
    thread.join(2)
    emitter.close()
    epochs: dict = {}
    for s in got:
        if isinstance(s, (GGA, RMC)):
            epochs.setdefault(s.time, {})[s.kind] = s.t_mono
    gaps = [abs(e["GGA"] - e["RMC"]) for e in epochs.values() if len(e) == 2]
    # On a real UART the bytes take time: ArduPilot's window over GGA, RMC and VTG.
    epoch = emitter.encode(fix_at(dt.datetime.now(dt.timezone.utc)))
    wire = {baud: round(1000 * line_budget(epoch, baud, 1.0).fix_window_s, 1) for baud in (4800, 9600, 115200)}
    return {"epochs": len(gaps), "max_gga_rmc_gap_ms": 1000 * max(gaps), "uart_fix_window_ms": wire,
            "epoch_bytes": sum(map(len, epoch))}


def bench_compass(data: Path) -> dict:
    folder = data / "compass" / "hmc5883l"
    cal = fit_calibration(load_counts_csv(folder / "set-2__full-sphere.csv").gauss)
    out = {"calibration_residual_pct": 100 * cal.residual_rms, "field_ut": 100 * cal.field_ga}
    for name in ("set-2__unmoved-with-x-pointing-forward-10min.csv", "set-2__pan-along-z-pointing-up.csv"):
        s = replay_recording(folder / name, "hmc5883l", cal).summary()
        out[name] = {k: s[k] for k in ("samples", "duration_s", "heading_std_deg", "swing_deg",
                                       "unwrapped_change_deg")}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cycles", type=int, default=5)
    parser.add_argument("--json", help="also write the figures to this file")
    args = parser.parse_args()
    data = shared_data_dir()
    results = {}
    if data.is_dir():
        print("1. NMEA reader on the real logs ...", flush=True)
        results["reader"] = bench_reader(data)
        print("  ", results["reader"], flush=True)
    print(f"2. unplug and return, {args.cycles} cycles ...", flush=True)
    results["unplug"] = bench_unplug(args.cycles)
    print("  ", results["unplug"], flush=True)
    print("3. GGA-RMC arrival gap at 10 Hz ...", flush=True)
    results["epoch_gap"] = bench_epoch_gap()
    print("  ", results["epoch_gap"], flush=True)
    if data.is_dir():
        print("4. compass replay ...", flush=True)
        results["compass"] = bench_compass(data)
        print("  ", json.dumps(results["compass"], indent=1), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
