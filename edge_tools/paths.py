"""Where the project finds things on disk."""

from __future__ import annotations

import os
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parent.parent
SHARED_DATA_ENV = "EDGE_SHARED_DATA"
CALIB_DIR = PROJECT_ROOT / "calib"


def shared_data_dir() -> Path:
    """The real recordings beside the project: ``$EDGE_SHARED_DATA``, by default
    ``../shared/data`` from the project root. It may not exist (a user's fresh clone)."""
    return Path(os.environ.get(SHARED_DATA_ENV, PROJECT_ROOT.parent / "shared" / "data"))
