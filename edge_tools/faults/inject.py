"""Fault-injection runs of ``edge run`` on pseudo-terminals and emulators (issue 14, item 15).

Each scenario runs the real service in the :mod:`.live` rig with one kind of fault and checks
what an integrator would: the service stays up and stops cleanly on SIGTERM, no traceback, the
NMEA output keeps its rate (epochs lost counted), no output fix claims a position far from the
truth, and the fault shows as a health transition where it should.

Scenarios: ``gps-poison`` (valid-checksum sentences with half a position, a 400-digit speed,
absurd fields, a 45 KB ``D3 03 FF`` burst, random bytes, between good epochs), ``gps-loss``
(the receiver stops: GPS ``lost``), ``compass-dropout`` (the emulated chip stops answering on the
bus: ``stale``), ``compass-frozen`` (its output registers freeze: ``frozen``), ``camera-stall``
(the video ends: camera ``stale``).
"""

from __future__ import annotations

import random
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from firmware_bridge.nmea.checksum import nmea_checksum

from .live import Poison, RigResult, offset_m, run_rig


def sentence(body: str) -> bytes:
    """``$body*CS\\r\\n`` with a valid checksum."""
    return f"${body}*{nmea_checksum(body):02X}\r\n".encode()


def poison_sentences() -> list[tuple[str, bytes]]:
    """The valid-checksum inputs that issue 14 found crashing or lying, as named poison."""
    digits = "9" * 400
    return [
        ("gga-empty-longitude", b"$GPGGA,123510,4807.038,N,,,1,08,0.9,545.4,M,46.9,M,,*27\r\n"),
        ("rmc-400-digit-speed", sentence(f"GPRMC,123511,A,4807.038,N,01131.000,E,{digits},084.4,230394,003.1,W")),
        ("gga-quality-99", sentence("GPGGA,123512,4807.038,N,01131.000,E,99,08,0.9,545.4,M,46.9,M,,")),
        ("gga-minus-5-satellites", sentence("GPGGA,123513,4807.038,N,01131.000,E,1,-5,0.9,545.4,M,46.9,M,,")),
        ("gga-infinite-hdop", sentence(f"GPGGA,123514,4807.038,N,01131.000,E,1,08,{digits},545.4,M,46.9,M,,")),
        ("gga-infinite-altitude", sentence(f"GPGGA,123515,4807.038,N,01131.000,E,1,08,0.9,{digits},M,46.9,M,,")),
        ("rmc-course-720", sentence("GPRMC,123516,A,4807.038,N,01131.000,E,000.5,720.0,230394,003.1,W")),
        ("rmc-variation-999.9", sentence("GPRMC,123517,A,4807.038,N,01131.000,E,000.5,084.4,230394,999.9,W")),
        ("gga-latitude-91", sentence("GPGGA,123518,9107.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")),
    ]


# the poison that must be refused and counted (the 999.9 variation is a receiver's placeholder: absent)
REFUSED_POISON = {name for name, _ in poison_sentences() if name != "rmc-variation-999.9"}


def poison_schedule(seconds: float, seed: int = 14, start_s: float = 8.0, every_s: float = 2.5) -> list[Poison]:
    """The poison sentences and byte bursts, one every ``every_s`` from ``start_s``, in turn."""
    rng = random.Random(seed)
    items = poison_sentences() + [("d3-03-ff-burst-45KB", b"\xd3\x03\xff" * 15000),
                                  ("random-bytes-4KB", bytes(rng.randrange(256) for _ in range(4096)))]
    out, t, k = [], start_s, 0
    while t < seconds - 3.0:
        name, data = items[k % len(items)]
        out.append(Poison(t + 0.5, name, data))       # half-way between two good epochs
        t += every_s
        k += 1
    return out


@dataclass
class Scenario:
    name: str
    seconds: float
    poison: bool = False
    compass_extra: str = ""
    camera_loop: bool = True
    gps_stop_after_s: float | None = None
    expect_health: tuple[str, str] | None = None     # (sensor, a state other than ok it must reach)


SCENARIOS = {
    "gps-poison": Scenario("gps-poison", 40.0, poison=True),
    "gps-loss": Scenario("gps-loss", 30.0, gps_stop_after_s=15.0, expect_health=("gps", "lost")),
    "compass-dropout": Scenario("compass-dropout", 30.0, compass_extra='emulated_fault = "nack@15"',
                                expect_health=("compass", "stale")),
    "compass-frozen": Scenario("compass-frozen", 30.0, compass_extra='emulated_fault = "freeze@15"',
                               expect_health=("compass", "frozen")),
    "camera-stall": Scenario("camera-stall", 30.0, camera_loop=False, expect_health=("camera", "stale")),
}


def judge(scenario: Scenario, result: RigResult, pose: dict, far_m: float = 50.0) -> dict:
    """The figures of one run and whether it passed."""
    gaps = result.gaps_s()
    valid = [f for _, f in result.fixes if f.has_fix]
    far = [f for f in valid if offset_m(f, pose) > far_m]
    expected = result.epochs_expected()
    lost = max(expected - len(result.fixes), 0)
    states = {(h.get("sensor"), h.get("new")) for h in result.health}
    health_ok = scenario.expect_health is None or any(
        s == scenario.expect_health[0] and n not in ("ok", None) for s, n in states)
    out = {
        "scenario": scenario.name, "seconds": round(result.seconds, 1), "epochs_read": len(result.fixes),
        "epochs_expected": expected, "epochs_lost": lost, "max_gap_s": round(max(gaps), 2) if gaps else None,
        "valid_fixes": len(valid), "fixes_far_from_truth": len(far), "exit_code": result.exit_code,
        "alive_until_stop": result.alive_until_stop, "stop_s": round(result.stop_s, 2),
        "traceback": result.traceback, "poison_sent": len(result.poison_sent),
        "health": sorted(f"{s}:{n}" for s, n in states), "expected_health": scenario.expect_health,
    }
    # what edge sent that a reader refuses (quality 99, a half position...) is a lie passed on
    out["output_sentences_refused"] = sum(result.output_rejected.values())
    # every poison sentence the line carried must be refused by name (a placeholder is absent instead)
    gps = ((result.summary.get("sources") or {}).get("gps") or {}).get("dropped") or {}
    refused = sum((gps.get("malformed_by_reason") or {}).values())
    due = sum(1 for name in result.poison_sent if name in REFUSED_POISON)
    out["poison_refused"], out["poison_due"] = refused, due
    out["crashes"] = int(not result.alive_until_stop or result.traceback or result.exit_code not in (0,))
    out["hangs"] = int(result.stop_s > 10.0 or (gaps and max(gaps) > 2.0))
    out["wrong_accepts"] = len(far) + int(not health_ok) + out["output_sentences_refused"] + max(due - refused, 0)
    out["passed"] = out["crashes"] == 0 and out["hangs"] == 0 and out["wrong_accepts"] == 0
    return out


def run_scenarios(names: list[str], workdir: str | None = None, models: str = "models", progress=print,
                  seconds_scale: float = 1.0) -> list[dict]:
    """Each named scenario through the rig; one clip rendered for all."""
    from ..bench_service import make_clip

    work = Path(workdir or tempfile.mkdtemp(prefix="edge-faults-"))
    work.mkdir(parents=True, exist_ok=True)
    progress(f"fault injection in {work}: rendering a camera clip")
    video, pose = make_clip(work, seconds=6.0)
    reports = []
    for name in names:
        sc = SCENARIOS[name]
        seconds = sc.seconds * seconds_scale
        progress(f"{name}: {seconds:g} s of edge run")
        t0 = time.monotonic()
        result = run_rig(work / name, seconds, video=video, pose=pose, models=models,
                         poison=poison_schedule(seconds) if sc.poison else (), compass_extra=sc.compass_extra,
                         camera_loop=sc.camera_loop, gps_stop_after_s=sc.gps_stop_after_s)
        report = judge(sc, result, pose)
        report["wall_s"] = round(time.monotonic() - t0, 1)
        progress(f"  {'passed' if report['passed'] else 'FAILED'}: {report['epochs_read']}/"
                 f"{report['epochs_expected']} epochs, max gap {report['max_gap_s']} s, "
                 f"{report['fixes_far_from_truth']} far fixes, health {report['health']}")
        reports.append(report)
    return reports
