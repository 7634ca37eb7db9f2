"""The CLI in-process, its standard output captured: (exit code, stdout)."""

from __future__ import annotations

import contextlib
import io

from edge_cli.main import main


def run_cli(argv) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue()
