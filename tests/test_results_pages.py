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


def test_a_fault_suite_part_kept_with_keep_names_its_own_command(tmp_path):
    """A part kept from an older run (``--keep``) is shown with the command and commit that
    measured it, on the page and in the README's rows, not with this run's command."""
    import importlib.util
    import json

    record = json.loads((ROOT / "docs" / "results" / "faults.json").read_text())
    assert record.get("soak"), "docs/results/faults.json has no soak part"
    record["command"] = "python scripts/fault_suite.py --fuzz-s 60 --seed 1 --inject all"
    record["provenance"] = dict(record["provenance"], commit="1" * 40)
    record["measured_at"] = {"fuzz": "1" * 40, "inject": "1" * 40, "soak": "2" * 40}
    record["commands"] = {"soak": "python scripts/fault_suite.py --fuzz-s 0 --inject none --soak-s 2700"}
    path, page = tmp_path / "faults.json", tmp_path / "faults.md"
    path.write_text(json.dumps(record))
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "fault_suite.py"), "--page-only", "--record",
                        str(path), "--page", str(page)], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "Measured at commit `2222222222` by `python scripts/fault_suite.py --fuzz-s 0 --inject none " \
           "--soak-s 2700`" in page.read_text()
    spec = importlib.util.spec_from_file_location("results_script", ROOT / "scripts" / "results.py")
    results = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(results)
    rows = results.fault_rows(record)
    soak = next(row for row in rows if "`edge run` soak" in row)
    assert soak.endswith("| `python scripts/fault_suite.py --fuzz-s 0 --inject none --soak-s 2700` |")
    fuzz = next(row for row in rows if row.startswith("| fuzzed"))
    assert fuzz.endswith("| `python scripts/fault_suite.py --fuzz-s 60 --seed 1 --inject all` |")
