"""Issue 14, item 14: CI runs every test. Each kind of skip has an EDGE_REQUIRE_* variable that
turns it into a failure (tests/conftest.py), and .ci/run sets them all."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REQUIREMENTS, import_or_fail, skip_or_fail

ROOT = Path(__file__).resolve().parents[1]
SKIPS = re.compile(r"pytest\.skip\(|importorskip\(|mark\.skipif\(|mark\.skip\b")
# skips still written with pytest's own calls (each to become skip_or_fail, import_or_fail or
# skip_or_fail_unless): file -> how many. Empty it as they are replaced.
PENDING: dict = {}


def test_ci_requires_every_kind_of_skip():
    script = (ROOT / ".ci" / "run").read_text()
    exported = set(re.findall(r"^export EDGE_REQUIRE_(\w+)=1$", script, re.M))
    assert exported == set(REQUIREMENTS)
    assert script.index("EDGE_REQUIRE_SHARED_DATA") < script.rindex("\nmake test")


def test_every_skip_goes_through_the_helper():
    found = {}
    for path in sorted((ROOT / "tests").glob("test_*.py")):
        n = len(SKIPS.findall(path.read_text()))
        if n:
            found[path.name] = n
    assert found == PENDING


def test_a_missing_requirement_skips_or_fails(monkeypatch):
    monkeypatch.delenv("EDGE_REQUIRE_SHARED_DATA", raising=False)
    with pytest.raises(pytest.skip.Exception, match="absent"):
        skip_or_fail("recordings absent", "SHARED_DATA")
    monkeypatch.setenv("EDGE_REQUIRE_SHARED_DATA", "1")
    with pytest.raises(pytest.fail.Exception, match="EDGE_REQUIRE_SHARED_DATA=1"):
        skip_or_fail("recordings absent", "SHARED_DATA")
    monkeypatch.setenv("EDGE_REQUIRE_TRAIN", "1")
    with pytest.raises(pytest.fail.Exception, match="no_such_module_here"):
        import_or_fail("no_such_module_here", "TRAIN")
    assert import_or_fail("json", "TRAIN").dumps([]) == "[]"
    with pytest.raises(KeyError):
        skip_or_fail("x", "SHARED_DAT")


@pytest.mark.parametrize("require, outcome", [(None, "1 skipped"), ("1", "1 error")])
def test_the_shared_data_fixture_fails_in_ci_without_the_recordings(require, outcome):
    env = {k: v for k, v in os.environ.items() if not k.startswith("EDGE_REQUIRE_")}
    env["EDGE_SHARED_DATA"] = "/nonexistent/shared/data"
    if require:
        env["EDGE_REQUIRE_SHARED_DATA"] = require
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        "tests/test_compass_real.py::test_every_recording_loads_and_padding_rows_are_dropped"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT, env=env)
    assert outcome in r.stdout, r.stdout[-2000:]
    if require:
        assert "EDGE_REQUIRE_SHARED_DATA=1" in r.stdout and r.returncode != 0
