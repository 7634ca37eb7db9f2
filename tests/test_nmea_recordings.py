"""Every real log and every project recording through the reader, counted independently."""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import pytest

from firmware_bridge.nmea.reader import read_nmea_file
from nmea_oracle import plain_checksum_counts, pynmeagps_counts

PROJECT_LOGS = sorted((Path(__file__).parent / "data" / "nmea").glob("*.nmea"))

# Sentences in ../shared with a correct checksum but fields nobody can read; the reader
# rejects them as malformed (pynmeagps accepts them as text). Listed to keep it honest.
KNOWN_MALFORMED = {
    "april6_2019.log": {"RMC": 1},  # date field '2208-1'
    "tcp-torture.log": {"GGA": 1},  # time field '|19322|1.00'
    "pygpsdata-nmeafoo2.log": {"RMC": 1},  # speed field 'X.138'
}


def checksum_valid_by_reader(log) -> Counter:
    """GGA/RMC with a right checksum, as the reader saw them: valid plus malformed."""
    out = Counter()
    for kind in ("GGA", "RMC"):
        n = log.stats.by_type.get(kind, 0) + log.stats.malformed_by_type.get(kind, 0)
        if n:
            out[kind] = n
    return out


def test_every_real_log_reads_and_its_counts_agree_with_independent_counts(nmea_logs):
    pynmeagps_failed = []
    for path in nmea_logs:
        log = read_nmea_file(path)  # must never raise
        ours = checksum_valid_by_reader(log)
        assert ours == plain_checksum_counts(path.read_bytes()), path.name
        try:
            other = pynmeagps_counts(path)
        except Exception as exc:  # pynmeagps itself fails on some logs
            pynmeagps_failed.append((path.name, repr(exc)))
        else:
            # pynmeagps accepts some garbled fields and rejects others: it lies between
            # our valid count and our checksum-valid count, type by type.
            for kind in ("GGA", "RMC"):
                assert log.stats.by_type[kind] <= other[kind] <= ours[kind], (path.name, kind)
        malformed = {k: v for k, v in log.stats.malformed_by_type.items() if k in ("GGA", "RMC")}
        assert malformed == KNOWN_MALFORMED.get(path.name, {}), path.name
        assert log.stats.valid + sum(log.stats.rejected.values()) == log.stats.sentences
    assert len(pynmeagps_failed) <= 1, pynmeagps_failed


def test_the_papers_receiver_log(shared_data):
    log = read_nmea_file(shared_data / "nmea" / "gpsd" / "bu353s4.log")
    assert log.stats.by_type["GGA"] == log.stats.by_type["RMC"] == len(log.fixes) == 25
    assert all(f.has_fix and f.utc is not None and f.utc.year == 2014 for f in log.fixes)
    assert all(-37.8 < f.lat_deg < -37.7 and 175.3 < f.lon_deg < 175.4 for f in log.fixes)


def test_degraded_logs_report_their_degradation(shared_data):
    never = read_nmea_file(shared_data / "nmea" / "gpsd" / "tn200.log")
    assert never.fixes and not any(f.has_fix for f in never.fixes)
    hdop = read_nmea_file(shared_data / "nmea" / "gpsd" / "bt451.log")
    assert any(f.hdop is not None and f.hdop > 50 for f in hdop.fixes)
    mixed = read_nmea_file(shared_data / "nmea" / "pynmeagps" / "pygpsdata-mixed.log")
    assert mixed.stats.framer.binary_frames["UBX"] >= 1


@pytest.mark.parametrize("path", PROJECT_LOGS, ids=lambda p: p.name)
def test_project_recordings_agree_with_independent_counts(path):
    log = read_nmea_file(path)
    assert checksum_valid_by_reader(log) == plain_checksum_counts(path.read_bytes())
    if "damaged" not in path.name:  # pynmeagps needs CR LF line ends; the damaged file has bare CRs
        assert checksum_valid_by_reader(log) == pynmeagps_counts(path)


def test_the_damaged_recording_loses_only_what_was_damaged():
    clean = read_nmea_file(Path(__file__).parent / "data" / "nmea" / "koganei-walk.nmea")
    damaged = read_nmea_file(Path(__file__).parent / "data" / "nmea" / "koganei-walk-damaged.nmea")
    rejected = damaged.stats.rejected
    assert set(rejected) == {"bad_checksum", "truncated", "too_long"}
    assert damaged.stats.framer.binary_frames == {"UBX": 1, "RTCM3": 1}
    assert damaged.stats.by_type["PUBX"] == 6
    # Every sentence of the clean recording is either in the damaged one or rejected there.
    lost = clean.stats.valid - (damaged.stats.valid - 6 - 1)  # minus PUBX and the no-fix GGA
    assert lost == rejected["bad_checksum"] + rejected["truncated"]
    clean_fixes = {f.utc: f for f in clean.fixes}
    for fix in damaged.fixes:
        if fix.utc in clean_fixes and fix.has_fix and "GGA" in fix.sentence_types:
            assert fix.lat_deg == clean_fixes[fix.utc].lat_deg


def test_a_replay_of_a_session_with_the_issues_poison_finishes(tmp_path):
    """Issue 14, items 1 and 2: a recorded session whose GPS bytes hold a GGA with an empty
    longitude and an RMC with a 400-digit speed (both with valid checksums) replays to the end."""
    import json

    from cli_runner import run_cli
    from edge.session import format as fmt
    from edge.session.reader import SessionReader
    from edge.session.writer import SessionWriter
    from firmware_bridge.nmea.checksum import frame_sentence
    from firmware_bridge.nmea.reader import NmeaReader
    from sim.session import generate_session

    clean, poisoned = tmp_path / "clean.mcap", tmp_path / "poisoned.mcap"
    generate_session(clean, "clear", 9.0, seed=3, camera=False, progress=None)
    poison = [b"$GPGGA,123510,4807.038,N,,,1,08,0.9,545.4,M,46.9,M,,*27\r\n",
              frame_sentence("GPRMC,012103.00,A,3542.6993,N,13931.4663,E," + "9" * 400 + ",84.4,131226,,,A")]
    source = SessionReader(clean)
    nmea_in = NmeaReader()
    with SessionWriter(poisoned, source.metadata) as out:
        for m in source.messages():
            if m.topic != fmt.TOPIC_NMEA:
                out.write(m.topic, m.log_time_ns, m.data)
                continue
            data = m.data["bytes"] + (poison.pop(0) if poison and b"GSA" in m.data["bytes"] else b"")
            out.nmea(m.log_time_ns, data)
            nmea_in.feed(data)
    assert not poison
    assert nmea_in.stats.malformed_by_reason == {"GGA.position:half_position": 1, "RMC.speed_mps:out_of_range": 1}
    rc, stdout = run_cli(["replay", poisoned, "--models", Path(__file__).resolve().parents[1] / "models", "--fast",
                          "--json", "--quiet"])
    assert rc == 0
    report = json.loads(stdout)
    assert report["counts"]["loop"]["gps_epochs"] >= 8 and report["counts"]["loop"]["initialised_by_gps"] == 1
    assert all(math.isfinite(report[k]["position_error_m"]["max"]) for k in ("fused", "gps"))
