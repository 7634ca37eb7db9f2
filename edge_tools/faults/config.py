"""Seeded fuzzing of the loop's configuration loader (``edge/loop/config.py``).

Inputs: ``systemd/edge.toml`` and a complete configuration (every key at its default), mutated
(keys and sections dropped, values of another TOML type, absurd numbers: 0, negative, 1e308,
nan, inf, huge integers, dates; strings with NUL, line breaks, sink specs such as ``tcp:99999``;
unknown keys and sections), half of them also as TOML text with junk spliced in.

- crash: any exception from :func:`~edge.loop.config.parse_config` or
  :func:`~edge.loop.config.config_from_dict` other than ``ConfigError``;
- hang: one input taking over :data:`HANG_S` seconds;
- wrong accept: a configuration that loads but breaks what start needs of it: a number outside
  ``RANGES`` (or not finite), a value outside ``CHOICES``, an output spec ``parse_sink_spec``
  refuses, or a component the service builds from it (the NMEA emitter, the compass driver, the
  chi-square gates) refusing it.
"""

from __future__ import annotations

import copy
import dataclasses
import datetime as dt
import math
import random
import time

from edge.fusion.chi2 import chi2_quantile
from edge.fusion.ekf import SENSORS
from edge.loop.config import CHOICES, ConfigError, LoopConfig, config_from_dict, parse_config, range_of
from edge.loop.sinkspec import SinkSpecError, parse_sink_spec
from firmware_bridge.compass import make_driver
from firmware_bridge.nmea_out.emitter import NmeaEmitter

from ..paths import PROJECT_ROOT
from .report import FuzzReport

HANG_S = 2.0
ABSURD_NUMBERS = (0, -1, -0.0, 1e308, -1e308, 5e-324, math.nan, math.inf, -math.inf, 2**63 - 1, -2**63,
                  10**30, 10**400, 1e400, 0.5, 7, 1e9)
JUNK_STRINGS = ("", " ", "\0", "a\nb", "tcp:99999", "tcp:abc", "tcp:0", "serial:/dev/x@0", "serial:", "pty:",
                "file:", "serial:@9600", "udp:9", "é" * 50, "x" * 5000, "emulated", "fp16", "GGA", "../../etc")
JUNK_TEXT = ("=", "[", "]", "[[a]]", '"', "'''", "\n[vision]\n", "\nbudget_ms = 1e999\n", "\0", "#", "{", "}",
             "\nrate_hz = nan\n", "\nx.y.z = 1\n", "\ncamera = 3\n", "inf", "\\u0000", "\n[output]\nnmea = [1]\n")


def to_toml(raw: dict) -> str:
    """TOML text of a configuration dict (sections of scalars, lists and inline tables)."""

    def value(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        if isinstance(v, (int, dt.date, dt.time)):
            return v.isoformat() if not isinstance(v, int) else str(v)
        if isinstance(v, str):
            return '"' + "".join(c if c.isprintable() and c not in '"\\' else f"\\u{ord(c):04x}" for c in v) + '"'
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{_key(k)} = {value(x)}" for k, x in v.items()) + "}"
        raise TypeError(f"no TOML for {type(v).__name__}")

    lines = [f"{_key(k)} = {value(v)}" for k, v in raw.items() if not isinstance(v, dict)]   # before any table
    for section, values in raw.items():
        if isinstance(values, dict):
            lines.append(f"[{_key(section)}]")
            lines.extend(f"{_key(k)} = {value(v)}" for k, v in values.items())
    return "\n".join(lines) + "\n"


def _key(k: str) -> str:
    return k if k and all(c.isascii() and (c.isalnum() or c in "_-") for c in k) else f'"{k}"'


def bases() -> list[dict]:
    """The shipped example and a configuration naming every key (at its default)."""
    from edge.loop.config import tomllib

    shipped = tomllib.loads((PROJECT_ROOT / "systemd" / "edge.toml").read_text())
    full = LoopConfig().to_json()
    return [shipped, full]


def _other_type(rng: random.Random, v):
    choices = [rng.choice(ABSURD_NUMBERS), rng.choice(JUNK_STRINGS), rng.random() < 0.5, [rng.choice(JUNK_STRINGS)],
               {"x": rng.choice(ABSURD_NUMBERS)}, dt.date(1979, 5, 27), dt.time(7, 32), [], {}, [1, "a"],
               [rng.choice(ABSURD_NUMBERS)]]
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        scale = rng.choice((-1, 10, 10**6)) if isinstance(v, int) else rng.choice((-1.0, 10.0, 1e6, 1e-6))
        choices += [str(v), v * scale, rng.choice(ABSURD_NUMBERS)] * 3
    if isinstance(v, list):
        choices += [v + [rng.choice(JUNK_STRINGS)], v * 3, [rng.choice(JUNK_STRINGS)] * 2, v[:1] * 2] * 2
    if isinstance(v, dict) and v:
        k = rng.choice(list(v))
        choices += [{**v, k: rng.choice(ABSURD_NUMBERS)}, {**v, k: "fast"}, {**v, "lidar": 1}] * 2
    return rng.choice(choices)


def mutate(rng: random.Random, raw: dict) -> dict:
    """One (mostly) to four mutations of a configuration dict (a deep copy)."""
    raw = copy.deepcopy(raw)
    for _ in range(rng.choice((1, 1, 1, 2, 3, 4))):
        sections = [s for s in raw if isinstance(raw[s], dict)]
        op = rng.random()
        if not sections or op < 0.05:
            raw[rng.choice(("camera", "vison", "output", "x"))] = _other_type(rng, {})
            continue
        section = rng.choice(sections)
        keys = list(raw[section])
        if op < 0.15 or not keys:
            if op < 0.10:
                del raw[section]
            else:
                raw[section][rng.choice(("rate", "budget_s", "nmea_out", "é", ""))] = rng.choice(ABSURD_NUMBERS)
            continue
        key = rng.choice(keys)
        if op < 0.25:
            del raw[section][key]
        else:
            raw[section][key] = _other_type(rng, raw[section][key])
    return raw


def splice_junk(rng: random.Random, text: str) -> str:
    """The text with junk inserted, a span deleted, a line repeated or the end cut off."""
    for _ in range(rng.randint(1, 3)):
        at = rng.randrange(len(text) + 1)
        op = rng.random()
        if op < 0.4:
            text = text[:at] + rng.choice(JUNK_TEXT) + text[at:]
        elif op < 0.6:
            text = text[:at] + text[at + rng.randint(1, 20):]
        elif op < 0.8:
            lines = text.splitlines(keepends=True) or [""]
            i = rng.randrange(len(lines))
            text = "".join(lines[:i + 1] + lines[i:])
        else:
            text = text[:at]
    return text


def _settings(cfg: LoopConfig):
    """Every setting: (dotted name, value); a table's entries one by one."""
    for section in dataclasses.fields(cfg):
        values = getattr(cfg, section.name)
        for f in dataclasses.fields(values):
            v = getattr(values, f.name)
            if isinstance(v, dict):
                yield from ((f"{section.name}.{f.name}.{k}", x) for k, x in v.items())
            else:
                yield f"{section.name}.{f.name}", v


def violations(cfg: LoopConfig) -> list[str]:
    """What is wrong with a loaded configuration (empty: nothing)."""
    out = []
    for name, v in _settings(cfg):
        bounds = range_of(name)
        if isinstance(v, (str, list)):
            if any(c in text for text in ([v] if isinstance(v, str) else v) for c in "\0\n\r"):
                out.append(f"{name}: a control character")
        elif isinstance(v, bool):
            continue
        elif not isinstance(v, (int, float)):
            out.append(f"{name}: a {type(v).__name__}")
        elif isinstance(v, float) and not math.isfinite(v):
            out.append(f"{name} = {v}")
        elif bounds is not None and not bounds[0] <= v <= bounds[1]:
            out.append(f"{name} = {v} outside {bounds}")
    for name, allowed in CHOICES.items():
        section, key = name.split(".")
        if getattr(getattr(cfg, section), key) not in allowed:
            out.append(f"{name} = {getattr(getattr(cfg, section), key)!r}")
    for spec in cfg.output.nmea:
        try:
            parse_sink_spec(spec)
        except SinkSpecError as exc:
            out.append(f"output.nmea: {exc}")
    try:                                   # what the service builds from the configuration
        NmeaEmitter([], sentences=tuple(cfg.output.sentences), talker=cfg.output.talker, rate_hz=cfg.output.rate_hz)
        options = {"rate_hz": cfg.compass.rate_hz, **({"address": cfg.compass.address} if cfg.compass.address else {})}
        make_driver(cfg.compass.chip, None, **options)
        for s in SENSORS:
            chi2_quantile(getattr(cfg.filter, f"gate_{s}"), 2)
        chi2_quantile(cfg.health.nis_probability, 4)
    except (ValueError, TypeError, ZeroDivisionError) as exc:
        out.append(f"a component refuses it: {exc}")
    if cfg.filter.history_s < cfg.gps.latency_s + 1.0:
        out.append("filter.history_s < gps.latency_s + 1")
    return out


def _one(report: FuzzReport, load, data) -> None:
    report.inputs += 1
    t0 = time.monotonic()
    try:
        cfg = load(data)
    except ConfigError as exc:
        if "\n" in str(exc).strip():
            report.fail("crashes", data, f"a ConfigError of several lines: {str(exc)[:80]!r}")
        cfg = None
    except Exception as exc:  # noqa: BLE001 - the finding: anything but ConfigError escaping
        report.fail("crashes", data, f"{type(exc).__name__}: {exc}")
        cfg = None
    if time.monotonic() - t0 > HANG_S:
        report.fail("hangs", data, f"{time.monotonic() - t0:.1f} s")
    if cfg is not None:
        wrong = violations(cfg)
        if wrong:
            report.fail("wrong_accepts", data, "; ".join(wrong)[:200])


def fuzz(seed: int, budget_s: float) -> FuzzReport:
    """Mutated configurations through the loader for ``budget_s`` seconds (deterministic inputs
    given ``seed``; their number depends on the machine's speed)."""
    rng = random.Random(seed)
    report = FuzzReport("config", seed)
    start = time.monotonic()
    base = bases()
    while time.monotonic() - start < budget_s:
        raw = mutate(rng, rng.choice(base))
        if rng.random() < 0.5:
            _one(report, config_from_dict, raw)
        else:
            try:
                text = to_toml(raw)
            except TypeError:
                continue
            _one(report, lambda t: parse_config(t, "fuzz.toml"), splice_junk(rng, text) if rng.random() < 0.6 else text)
    report.seconds = time.monotonic() - start
    return report
