"""Shared fixtures: the real recordings in ../shared/data, pseudo-terminals."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from edge_tools.paths import SHARED_DATA_ENV, shared_data_dir

PROJECT_DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """../shared/data (or $EDGE_SHARED_DATA); the test is skipped where it is absent."""
    path = shared_data_dir()
    if not path.is_dir():
        pytest.skip(f"real recordings not found at {path} (set {SHARED_DATA_ENV})")
    return path


@pytest.fixture(scope="session")
def nmea_logs(shared_data) -> list[Path]:
    logs = sorted((shared_data / "nmea").glob("*/*.log"))
    if not logs:
        pytest.skip(f"no NMEA logs under {shared_data / 'nmea'}")
    return logs


@pytest.fixture(scope="session")
def compass_dir(shared_data) -> Path:
    path = shared_data / "compass" / "hmc5883l"
    if not path.is_dir():
        pytest.skip(f"no HMC5883L recordings at {path}")
    return path


def require_tools(*names: str) -> None:
    """Skip (or, with EDGE_REQUIRE_GPSD=1 as in CI, fail) where a program is missing."""
    missing = [n for n in names if shutil.which(n) is None]
    if missing:
        message = f"{', '.join(missing)} not installed (Debian: gpsd gpsd-clients)"
        if os.environ.get("EDGE_REQUIRE_GPSD") == "1":
            pytest.fail(message)
        pytest.skip(message)


@pytest.fixture(scope="session")
def road_signs(shared_data) -> Path:
    path = shared_data / "road-signs"
    if not (path / "annotations").is_dir():
        pytest.skip(f"no road-sign photos at {path}")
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
# recording or start processes: `pytest -m "not slow"` leaves them out (under a minute here).
SLOW_MODULES = {
    "test_cli", "test_cli_reference", "test_compass_real", "test_detector_cli", "test_detector_runtime",
    "test_detector_training", "test_gpsd", "test_layers", "test_localization_suite", "test_localizer_training", "test_map", "test_real_clip",
    "test_loop_core", "test_nmea_output", "test_nmea_recordings", "test_place_recognition", "test_record_import",
    "test_replay", "test_results_pages", "test_service", "test_session", "test_sim_dataset", "test_sim_world",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.module.__name__.rsplit(".", 1)[-1] in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
