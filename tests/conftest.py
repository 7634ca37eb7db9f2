"""Shared fixtures: the real recordings in ../shared/data, pseudo-terminals; and skip_or_fail, the one
way a test skips for something missing (CI turns each kind into a failure: REQUIREMENTS)."""

from __future__ import annotations

import importlib
import os
import shutil
from pathlib import Path

import pytest

from edge_tools.paths import SHARED_DATA_ENV, shared_data_dir

PROJECT_DATA = Path(__file__).parent / "data"


# Each kind of test that skips where something is missing, and the variable that makes it fail
# instead (.ci/run sets them all: CI has everything, so a skip there is a broken machine).
REQUIREMENTS = {
    "SHARED_DATA": "the real recordings in ../shared/data ($EDGE_SHARED_DATA)",
    "GPSD": "gpsd and gpspipe (Debian gpsd, gpsd-clients)",
    "SYSTEMD": "systemd-analyze (Debian systemd) and .venv/bin/edge (make test)",
    "TRAIN": "the train extra (torch, onnx)",
    "DEV": "the dev extra's test tools (pycocotools, scipy)",
    "MODELS": "the shipped models in models/",
}


def required(requirement: str) -> bool:
    """Whether $EDGE_REQUIRE_<requirement> is 1: a missing ``requirement`` is then a failure."""
    if requirement not in REQUIREMENTS:
        raise KeyError(f"unknown requirement {requirement!r}; known: {', '.join(REQUIREMENTS)}")
    return os.environ.get(f"EDGE_REQUIRE_{requirement}") == "1"


def skip_or_fail(reason: str, requirement: str):
    """Skip the test for ``reason``, or fail it where $EDGE_REQUIRE_<requirement>=1 (CI)."""
    if required(requirement):
        pytest.fail(f"{reason} (EDGE_REQUIRE_{requirement}=1: {REQUIREMENTS[requirement]} must be present)",
                    pytrace=False)
    pytest.skip(reason)


def import_or_fail(module: str, requirement: str, reason: str | None = None):
    """``pytest.importorskip`` that fails where $EDGE_REQUIRE_<requirement>=1."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        skip_or_fail(reason or f"could not import {module!r}: {exc}", requirement)


def skip_or_fail_unless(condition: bool, reason: str, requirement: str) -> pytest.MarkDecorator:
    """``pytest.mark.skipif(not condition, reason=reason)`` that fails where
    $EDGE_REQUIRE_<requirement>=1 (checked as the test is set up)."""
    required(requirement)
    return pytest.mark.edge_requires(condition, reason, requirement)


def pytest_configure(config):
    config.addinivalue_line("markers", "edge_requires(condition, reason, requirement): skip_or_fail_unless")


def pytest_runtest_setup(item):
    for mark in item.iter_markers("edge_requires"):
        condition, reason, requirement = mark.args
        if not condition:
            skip_or_fail(reason, requirement)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """../shared/data (or $EDGE_SHARED_DATA); the test is skipped where it is absent (fails with
    EDGE_REQUIRE_SHARED_DATA=1)."""
    path = shared_data_dir()
    if not path.is_dir():
        skip_or_fail(f"real recordings not found at {path} (set {SHARED_DATA_ENV})", "SHARED_DATA")
    return path


@pytest.fixture(scope="session")
def nmea_logs(shared_data) -> list[Path]:
    logs = sorted((shared_data / "nmea").glob("*/*.log"))
    if not logs:
        skip_or_fail(f"no NMEA logs under {shared_data / 'nmea'}", "SHARED_DATA")
    return logs


@pytest.fixture(scope="session")
def compass_dir(shared_data) -> Path:
    path = shared_data / "compass" / "hmc5883l"
    if not path.is_dir():
        skip_or_fail(f"no HMC5883L recordings at {path}", "SHARED_DATA")
    return path


def require_tools(*names: str) -> None:
    """Skip (or, with EDGE_REQUIRE_GPSD=1 as in CI, fail) where a program is missing."""
    missing = [n for n in names if shutil.which(n) is None]
    if missing:
        skip_or_fail(f"{', '.join(missing)} not installed (Debian: gpsd gpsd-clients)", "GPSD")


@pytest.fixture(scope="session")
def road_signs(shared_data) -> Path:
    path = shared_data / "road-signs"
    if not (path / "annotations").is_dir():
        skip_or_fail(f"no road-sign photos at {path}", "SHARED_DATA")
    return path


@pytest.fixture(scope="session")
def tiny_sim_dataset(tmp_path_factory) -> Path:
    """A 16-image simulated data set (about 3 s to render), shared by the detector tests."""
    from sim.dataset import generate_dataset

    out = tmp_path_factory.mktemp("sim-tiny")
    generate_dataset(out, seed=3, preset="tiny", workers=1)
    return out


@pytest.fixture(scope="session")
def road_signs_or_none() -> Path | None:
    path = shared_data_dir() / "road-signs"
    return path if (path / "annotations").is_dir() else None


# Modules whose tests render, train, load the shipped models, replay sessions, read every real
# recording or start processes: `pytest -m "not slow"` leaves them out (under a minute here);
# single tests that wait seconds of real time or run a model carry @pytest.mark.slow themselves.
SLOW_MODULES = {
    "test_cli", "test_cli_reference", "test_compass_real", "test_detector_cli", "test_detector_runtime",
    "test_detector_training", "test_gpsd", "test_layers", "test_localization_suite", "test_localizer_training", "test_map", "test_real_clip",
    "test_loop_core", "test_nmea_output", "test_nmea_recordings", "test_place_recognition", "test_record_import",
    "test_replay", "test_results_pages", "test_service", "test_session", "test_sim_dataset", "test_sim_world",
    "test_autopilot_contract", "test_fault_injection", "test_session_faults", "test_dataset_merge", "test_tilt_replay",
    "test_structure_map",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.module.__name__.rsplit(".", 1)[-1] in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
