"""Every real log and every project recording through the reader, counted independently."""

from __future__ import annotations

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
