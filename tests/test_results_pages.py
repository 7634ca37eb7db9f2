"""The results pages and the README's headline table are generated from the committed JSON:
a page edited by hand, or JSON re-measured without regenerating the pages, fails here."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_results_pages_match_their_json():
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "results.py"), "--check"], capture_output=True,
                       text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 0, r.stdout[-3000:] + "\nrun `python scripts/results.py` to regenerate them"


def test_the_fault_suite_page_matches_its_json(tmp_path):
    record = ROOT / "docs" / "results" / "faults.json"
    assert record.is_file(), "docs/results/faults.json: run `python scripts/fault_suite.py`"
    page = tmp_path / "faults.md"
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "fault_suite.py"), "--page-only", "--record",
                        str(record), "--page", str(page)], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    assert page.read_text() == (ROOT / "docs" / "results" / "faults.md").read_text(), \
        "run `python scripts/fault_suite.py --page-only` to regenerate docs/results/faults.md"
