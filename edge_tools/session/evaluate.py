"""How a session's raw sensors compare with its truth (simulated sessions carry one).

The NMEA bytes go through the project's reader and the compass counts through the
HMC5883L emulator and driver, as ``edge replay`` will take them; errors are horizontal
metres (ENU around the session's datum) and absolute degrees.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass

import numpy as np

from firmware_bridge.nmea.reader import NmeaReader

from edge.angles import abs_angle_error, unwrap_deg, wrap_360
from edge.compass.calibration import CompassCalibration
from edge.compass.replay import replay_recording
from edge.geodesy import Datum, geodetic_to_local
from edge.session.channels import compass_recording, nmea_chunks, truth
from edge.session.reader import SessionReader


@dataclass
class GpsTrack:
    t_s: np.ndarray  # from the session start
    east_m: np.ndarray
    north_m: np.ndarray
    error_m: np.ndarray
    hdop: np.ndarray


def gps_against_truth(reader: SessionReader) -> GpsTrack:
    """Every GPS epoch with a fix, placed in ENU and compared with the true position."""
    meta = reader.metadata
    datum = Datum(**meta["datum"])
    start = dt.datetime.fromisoformat(meta["start_utc"])
    tr = truth(reader)
    tt = (tr["t_ns"] - int(start.timestamp() * 1e9)) / 1e9
    nmea = NmeaReader()
    for _, data in nmea_chunks(reader):
        nmea.feed(data)
    nmea.flush()
    rows = []
    for fix in nmea.take_fixes():
        if not fix.has_fix or fix.utc is None:
            continue
        t = (fix.utc - start).total_seconds()
        e, n = geodetic_to_local(fix.lat_deg, fix.lon_deg, datum)
        err = math.hypot(e - np.interp(t, tt, tr["east_m"]), n - np.interp(t, tt, tr["north_m"]))
        rows.append((t, float(e), float(n), err, fix.hdop if fix.hdop is not None else np.nan))
    arr = np.array(rows, float).reshape(-1, 5)
    return GpsTrack(*arr.T)


def compass_against_truth(reader: SessionReader) -> tuple[np.ndarray, np.ndarray]:
    """(t_s, absolute error of the true heading in degrees) per compass sample."""
    recording, config = compass_recording(reader)
    cal = config.get("calibration")
    replay = replay_recording(recording, "hmc5883l", CompassCalibration.from_json(cal) if cal else None,
                              declination_deg=config.get("declination_deg", 0.0))
    tr = truth(reader)
    tt = (tr["t_ns"] - tr["t_ns"][0]) / 1e9
    t = np.array([r.t for r in replay.readings]) - recording.t_s[0]
    expected = wrap_360(np.interp(t, tt, unwrap_deg(tr["heading_true_deg"])))
    return t, abs_angle_error(replay.heading_true_deg, expected)
