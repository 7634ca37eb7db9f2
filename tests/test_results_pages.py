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
