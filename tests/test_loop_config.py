"""The loop's TOML configuration: refused with the key and the reason, never half-read."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from edge.loop.config import ConfigError, check_devices, config_from_dict, load_config

ROOT = Path(__file__).resolve().parents[1]


def test_the_shipped_example_is_valid_and_complete():
    cfg = load_config(ROOT / "systemd" / "edge.toml")
    assert cfg.vision.budget_ms == 100.0 and cfg.vision.fuse == "landmarks"
    assert cfg.output.nmea[0].startswith("serial:/dev/ttyS1@") and cfg.compass.declination_deg == -7.6


@pytest.mark.parametrize("raw, words", [
    ({"vision": {"budget_s": 0.1}}, ["unknown key vision.budget_s", "did you mean budget_ms"]),
    ({"vison": {}}, ["unknown section [vison]", "did you mean [vision]"]),
    ({"vision": {"budget_ms": "100 ms"}}, ["vision.budget_ms", "units go in the key's name"]),
    ({"vision": {"budget_ms": 5000}}, ["vision.budget_ms = 5000", "outside"]),
    ({"output": {"rate_hz": 20}}, ["output.rate_hz = 20"]),
    ({"output": {"nmea": ["udp:9"]}}, ["udp:9", "pty:PATH"]),
    ({"output": {"vision_quality": 4}}, ["vision_quality", "1, 6"]),
    ({"vision": {"methods": ["edge", "sonar"]}}, ["sonar"]),
    ({"vision": {"fuse": "edge_compass", "methods": ["edge_compass"]}}, ["count the compass twice"]),
    ({"gps": {"baud": 4800.5}}, ["gps.baud", "whole number"]),
    ({"filter": {"history_s": 0.5}}, ["history_s", "drop every GPS fix"]),
    ({"filter": {"max_lag_s": 2.0}}, ["unknown key filter.max_lag_s"]),
    ({"filter": {"gate_vision": 1.0}}, ["filter.gate_vision = 1.0", "outside"]),
    ({"filter": {"gate_sonar": 0.9}}, ["unknown key filter.gate_sonar"]),
    ({"vision": {"latency": "guessed"}}, ["vision.latency", "modelled, measured"]),
    ({"vision": {"fuse_fallback": ["edge_compass"]}}, ["vision.fuse_fallback", "cannot be fused"]),
    ({"vision": {"latency_ms": {"detector": "fast"}}}, ["vision.latency_ms.detector"]),
    ({"vision": {"latency_ms": {"lidar": 3}}}, ["vision.latency_ms", "lidar"]),
    ({"filter": {"gps_bias_tau_s": 0}}, ["gps_bias_tau_s"]),
    ({"vision": {"reset_after": 0}}, ["reset_after"]),
    ({"vision": {"fuse": "cnn", "methods": ["cnn"]}}, ["states its uncertainty"]),
    ({"vision": {"on_map": "landmarks"}}, ["vision.on_map", "structure, configured"]),
])
def test_bad_configurations_are_refused_with_the_reason(raw, words):
    with pytest.raises(ConfigError) as err:
        config_from_dict(raw)
    for w in words:
        assert w in str(err.value)


def test_one_set_of_defaults():
    """The loop runs its components' own defaults: what their unit tests test is what the product uses."""
    from edge.fusion.compass_health import CompassHealthConfig
    from edge.fusion.ekf import FilterConfig
    from edge.fusion.gps_health import HealthConfig
    from edge.loop.config import LoopConfig

    cfg = LoopConfig()
    assert cfg.filter == FilterConfig() and cfg.health == HealthConfig()
    assert cfg.compass_health == CompassHealthConfig()


def test_on_a_map_with_structure_vision_is_structure_alone_unless_the_file_chose():
    cfg = config_from_dict({})
    street = (list(cfg.vision.methods), cfg.vision.fuse)
    assert cfg.vision.for_map(False) is None and (cfg.vision.methods, cfg.vision.fuse) == street
    assert "structure" in cfg.vision.for_map(True)
    assert cfg.vision.methods == ["structure"] and cfg.vision.fuse_order == ("structure",)
    for raw in ({"methods": ["place", "landmarks"]}, {"fuse": "place"}, {"fuse_fallback": ["place"]}):
        chose = config_from_dict({"vision": raw})
        assert chose.vision.on_map == "configured"
        before = (list(chose.vision.methods), chose.vision.fuse_order)
        assert chose.vision.for_map(True) is None
        assert (chose.vision.methods, chose.vision.fuse_order) == before
    kept = config_from_dict({"vision": {"methods": ["place", "landmarks"], "on_map": "structure"}})
    kept.vision.for_map(True)
    assert kept.vision.methods == ["structure"]          # said in so many words: the map's way wins


def test_a_latency_table_keeps_the_stages_it_does_not_name():
    cfg = config_from_dict({"vision": {"latency_ms": {"detector": 40}}})
    assert cfg.vision.latency_ms["detector"] == 40.0 and cfg.vision.latency_ms["place"] > 0


def test_missing_devices_are_named(tmp_path):
    cfg = config_from_dict({"camera": {"source": str(tmp_path / "nope.avi")}, "gps": {"port": "/dev/ttyNOPE"},
                            "compass": {"bus": "7"}, "vision": {"models": str(ROOT / "models")}})
    problems = " | ".join(check_devices(cfg))
    assert "nope.avi: no such device or file" in problems and "/dev/ttyNOPE: no such device" in problems
    assert "/dev/i2c-7" in problems and "publish nothing" in problems


@pytest.mark.slow
def test_edge_run_refuses_a_bad_file_at_start(tmp_path):
    bad = tmp_path / "edge.toml"
    bad.write_text('[vision]\nbudget_s = 0.1\n')
    r = subprocess.run([sys.executable, "-m", "edge_cli.main", "run", "--config", str(bad)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "did you mean budget_ms" in r.stderr
    bad.write_text('[camera]\nsource = "/dev/video9"\n[gps]\nport = "/dev/ttyUSB9"\n[compass]\nbus = "emulated"\n'
                   '[output]\nnmea = ["file:/tmp/x.nmea"]\n')
    r = subprocess.run([sys.executable, "-m", "edge_cli.main", "run", "--config", str(bad)],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 2 and "/dev/video9: no such device" in r.stderr and "/dev/ttyUSB9" in r.stderr
