"""Is the detector what limits the geometric localizer? The geometric solve from the labelled
boxes against the same from the detected boxes, on a data set's test images.

    .venv/bin/python scripts/geometric_blame.py [--data data/sim-paper] [--models models]
"""

from __future__ import annotations

import argparse
import collections
import math
import sys
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from edge_tools.localization.dataset import load_geo_set
from edge.localization.geometric import Observation, locate
from edge.localization.suite import LocalizationSuite, find_suite


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/sim-paper")
    ap.add_argument("--models", default="models")
    ap.add_argument("--within-m", type=float, default=3.0)
    args = ap.parse_args()
    suite = LocalizationSuite(find_suite(args.models), methods=("geometric",))
    gs = load_geo_set(args.data, "test")
    outcome, missed, extra = collections.Counter(), collections.Counter(), collections.Counter()
    for i, s in enumerate(gs.samples):
        labelled = [Observation(gs.classes[int(k) - 1], float((b[0] + b[2]) / 2), float(b[3] - b[1]))
                    for b, k in zip(s.boxes, s.labels)]
        detected = suite.observations(suite.detector.detect(cv2.imread(str(s.image))))
        good = []
        for obs in (labelled, detected):
            fix = locate(obs, suite.landmarks, suite.geometric_cfg)
            good.append(fix is not None and math.hypot(fix.east_m - s.east_m, fix.north_m - s.north_m) <= args.within_m)
        outcome[tuple(good)] += 1
        if good[0] and not good[1]:
            want = collections.Counter(o.cls for o in labelled)
            got = collections.Counter(o.cls for o in detected)
            missed.update({c: want[c] - got[c] for c in want if want[c] > got[c]})
            extra.update({c: got[c] - want[c] for c in got if got[c] > want[c]})
        if (i + 1) % 100 == 0:
            print(f"  {i + 1}/{len(gs)}", file=sys.stderr)
    n = len(gs)
    print(f"{n} test images; fixed within {args.within_m} m from labelled boxes: {outcome[(True, True)] + outcome[(True, False)]}, "
          f"from detected boxes: {outcome[(True, True)] + outcome[(False, True)]}")
    print(f"  both {outcome[(True, True)]}, labels only {outcome[(True, False)]}, detections only "
          f"{outcome[(False, True)]}, neither {outcome[(False, False)]}")
    print(f"  where labels fix it and detections do not: missed boxes {dict(missed)}, extra boxes {dict(extra)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
