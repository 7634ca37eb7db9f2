"""The layers: the robot's runtime (edge/, firmware_bridge/) apart from the tools, the simulator,
the trainers and the command line (pyproject.toml's [tool.importlinter] contracts)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
# what the runtime and `edge --help` must not load (top-level module names)
NOT_AT_RUN_TIME = ("matplotlib", "PIL", "torch", "sim", "edge_train", "edge_tools", "edge_cli")


def loaded_after(code: str) -> set[str]:
    """The top-level modules a fresh interpreter holds after ``code``."""
    probe = code + "\nimport json, sys\nprint(json.dumps(sorted({m.partition('.')[0] for m in sys.modules})))"
    r = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return set(json.loads(r.stdout.splitlines()[-1]))


def test_the_import_contracts_hold():
    lint = BIN / "lint-imports"
    if not lint.exists():
        pytest.fail(f"{lint} not installed (the dev extra has import-linter)")
    r = subprocess.run([str(lint)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_runtime_entry_modules_load_no_tool():
    loaded = loaded_after("import edge.loop.service, edge.loop.replay, edge.record")
    assert not loaded & set(NOT_AT_RUN_TIME), sorted(loaded & set(NOT_AT_RUN_TIME))


@pytest.mark.parametrize("argv", [["--help"], ["run", "--config", "systemd/edge.toml", "--check"]])
def test_the_command_line_imports_only_what_the_command_needs(argv):
    loaded = loaded_after("from edge_cli.main import main\n"
                          f"try:\n    main({argv!r})\nexcept SystemExit:\n    pass")
    assert not loaded & set(NOT_AT_RUN_TIME) - {"edge_cli"}, sorted(loaded & set(NOT_AT_RUN_TIME))


def test_the_cli_knows_the_simulators_scenarios():
    from edge_cli.session_cmd import SCENARIOS
    from sim.session import SCENARIOS as SIM_SCENARIOS

    assert SCENARIOS == SIM_SCENARIOS


@pytest.mark.parametrize("missing, argv, extra", [
    ("matplotlib", ["simulate", "preview", "--out", "{tmp}/sheet.png"], "sim"),
    ("torch", ["train", "detector", "--data", "{tmp}", "--name", "x"], "train"),
    ("PIL", ["import", "dataset", "--images", "{tmp}", "--boxes", "{tmp}", "--out", "{tmp}/out"], "tools"),
    ("matplotlib", ["calibrate", "compass", "{tmp}/none.csv", "--plot", "{tmp}/cal.png"], "tools"),
])
def test_a_missing_extra_is_one_line_naming_it(tmp_path, missing, argv, extra):
    argv = [a.format(tmp=tmp_path) for a in argv]
    code = (f"import sys\nsys.modules[{missing!r}] = None   # as if the extra were not installed\n"
            f"from edge_cli.main import main\nsys.exit(main({argv!r}))")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and f"needs the '{extra}' extra: pip install 'edge[{extra}]'" in lines[0], r.stderr
    assert "Traceback" not in r.stderr
