"""docs/cli.md is the `edge` command's --help as it is now (scripts/cli_reference.py writes it)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_cli_reference_is_current():
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / "cli_reference.py"), "--check"],
                            cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, (
        "docs/cli.md does not match `edge --help`; run `python scripts/cli_reference.py` to refresh it\n"
        + result.stdout + result.stderr)
