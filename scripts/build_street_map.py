"""The simulated street as a built map (issue 13): the shipped map, ``maps/sim-street``, the
street the default configuration localizes in (``vision.map``), built by the user's own
command, ``edge map build``, from two simulated survey drives of the street's sidewalks (seed
100: area1, seed 101: area2) recorded with an RTK-grade receiver (``edge simulate session
--scenario survey --gps-grade rtk``, 5 frames/s, as long as each seed's route takes).

    .venv/bin/python scripts/build_street_map.py [--out maps/sim-street] [--sessions data/sessions]

The surveys are rendered where missing (``scripts/eval_maps.py``'s ``rtk`` map, the same
files). COLMAP runs on one thread, so the same surveys give the same map, bit for bit; the
map's manifest records the command, the commit and the machine.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
from eval_maps import MAPS, edge, render  # noqa: E402


def _from_root(path: Path) -> Path:
    """``path`` as the edge commands, run from the repository root, are given it: relative there
    where it lies inside the repository (the map's manifest records it), else absolute."""
    path = path.resolve()
    return path.relative_to(ROOT) if path.is_relative_to(ROOT) else path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "maps" / "sim-street"), help="the map folder (replaced)")
    ap.add_argument("--sessions", default=str(ROOT / "data" / "sessions"),
                    help="where the survey drives are (rendered if missing)")
    ap.add_argument("--workers", type=int, default=2, help="rendering processes")
    args = ap.parse_args(argv)
    sessions = Path(args.sessions).resolve()
    sessions.mkdir(parents=True, exist_ok=True)
    surveys = [_from_root(render(sessions, seed, grade, args.workers)) for seed, grade in MAPS["rtk"]]
    out = Path(args.out).resolve()
    if out.exists():
        shutil.rmtree(out)
    print(f"building {out} from {', '.join(str(p) for p in surveys)} (COLMAP on one thread)...",
          file=sys.stderr, flush=True)
    r = edge("map", "build", *surveys, "--out", _from_root(out), "--threads", 1, "--name", "sim-street")
    sys.stderr.write(r.stderr[-2000:])
    print(r.stdout, end="")
    return r.returncode


if __name__ == "__main__":
    raise SystemExit(main())
