"""``edge eval localization``: every method of a suite on a geotagged test set, Table 2 as the
paper defines it, the calibration of the stated uncertainties, plots."""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np

from .dataset import GeoSet
from .metrics import PAPER_TABLE2, table2, table2_errors, within_sigma
from edge.localization.suite import ALL_METHODS, LocalizationSuite

PAPER_NAMES = {"frcnn_ffnn": "Faster R-CNN + FFNN", "cnn": "CNN", "alexnet": "AlexNet"}


def reference(gs: GeoSet, datum, kind: str = "truth") -> dict[str, np.ndarray]:
    """What estimates are scored against: the simulator's truth (default, where the set has
    it) or the recorded geotags (what the paper's phone recorded); east and north in the
    frame of ``datum`` (the suite's, where the estimates are)."""
    from edge.geodesy import geodetic_to_local
    if kind == "truth" and gs.has_truth:
        lat, lon, comp = gs.array("true_latitude"), gs.array("true_longitude"), gs.array("true_mag_deg")
    else:
        lat, lon, comp = gs.array("latitude"), gs.array("longitude"), gs.array("compass_deg")
    e, n = geodetic_to_local(lat, lon, datum)
    return {"latitude": lat, "longitude": lon, "compass": comp, "east": np.asarray(e), "north": np.asarray(n)}


def run_suite(suite: LocalizationSuite, gs: GeoSet, progress=None) -> tuple[dict[str, list], list[float]]:
    """Per method, one estimate or None per image; and the seconds each image took."""
    per: dict[str, list] = {m: [] for m in suite.methods}
    seconds = []
    for i, s in enumerate(gs.samples):
        img = cv2.imread(str(s.image), cv2.IMREAD_COLOR)
        if img is None:
            raise OSError(f"{s.image}: cannot read the image")
        t0 = time.perf_counter()
        # a survey image is left out of the place database while it is queried
        res = suite.localize(img, compass_deg=s.compass_deg, exclude_survey_image=s.image.name)
        seconds.append(time.perf_counter() - t0)
        for m in suite.methods:
            per[m].append(res.estimates.get(m))
        if progress and ((i + 1) % 50 == 0 or i + 1 == len(gs)):
            progress(f"  {i + 1}/{len(gs)} images, {1e3 * np.mean(seconds):.0f} ms each (all methods)")
    return per, seconds


def score(per: dict[str, list], ref: dict[str, np.ndarray]) -> tuple[dict, dict]:
    """Table 2 per method (over the images it gave an estimate for, with ``coverage``), the
    calibration of stated sigmas, and the per-image errors for plots."""
    methods, errors = {}, {}
    n = len(ref["latitude"])
    for m, ests in per.items():
        idx = np.array([i for i, e in enumerate(ests) if e is not None], int)
        if idx.size == 0:
            methods[m] = {"images": 0, "coverage": 0.0}
            continue
        got = [ests[i] for i in idx]
        err = table2_errors([e.latitude for e in got], [e.longitude for e in got], [e.compass_deg for e in got],
                            ref["latitude"][idx], ref["longitude"][idx], ref["compass"][idx])
        res = {"images": int(idx.size), "coverage": float(idx.size / n), **table2(err)}
        if all(e.sigma_m is not None for e in got):
            de = np.abs(np.array([e.east_m for e in got]) - ref["east"][idx])
            dn = np.abs(np.array([e.north_m for e in got]) - ref["north"][idx])
            sig = np.array([e.sigma_m for e in got])
            sh = np.array([e.sigma_heading_deg for e in got])
            res["uncertainty"] = {
                "position_within_1sigma": within_sigma(np.concatenate([de, dn]), np.concatenate([sig, sig])),
                "heading_within_1sigma": within_sigma(err["compass_deg"], sh),
                "distance_within_sigma_radius": within_sigma(err["distance_m"], 1.515 * sig),
                "mean_sigma_m": float(sig.mean()), "mean_sigma_heading_deg": float(sh.mean()),
                "definition": "fraction of per-axis |error| <= sigma (68.3 % for an honest Gaussian); "
                              "distance against the 68 % radius 1.515 sigma of a circular Gaussian"}
        sources = [e.source for e in got]
        if len(set(sources)) > 1:
            res["sources"] = {s: sources.count(s) for s in sorted(set(sources))}
        methods[m] = res
        errors[m] = {"index": idx, **err, "east": np.array([e.east_m for e in got]),
                     "north": np.array([e.north_m for e in got])}
    return methods, errors


def area_breakdown(errors: dict, ref: dict[str, np.ndarray], areas: list[str]) -> dict:
    """Per method and area (the data set's ``area`` column): images, mean distance (m), mean
    compass error (deg), and the share of estimates nearer another area's centre (the centroid
    of the reference positions of its images) than their own: a wrong place, not an imprecise
    one. Empty where the set names fewer than two areas."""
    names = sorted(set(areas) - {""})
    if len(names) < 2:
        return {}
    areas_a = np.asarray(areas)
    centres = {a: np.array([ref["east"][areas_a == a].mean(), ref["north"][areas_a == a].mean()]) for a in names}
    out = {}
    for m, err in errors.items():
        idx = err["index"]
        est = np.c_[err["east"], err["north"]]
        own = areas_a[idx]
        dist_to = {a: np.hypot(*(est - c).T) for a, c in centres.items()}
        nearest = np.array(names)[np.argmin(np.c_[tuple(dist_to[a] for a in names)], axis=1)]
        rows = {}
        for a in names:
            sel = own == a
            if not sel.any():
                continue
            rows[a] = {"images": int(sel.sum()), "distance_mean_m": float(err["distance_m"][sel].mean()),
                       "compass_mean_deg": float(err["compass_deg"][sel].mean()),
                       "nearer_another_area": float(np.mean(nearest[sel] != a))}
        out[m] = rows
    spread = float(np.hypot(*(centres[names[0]] - centres[names[1]]))) if len(names) == 2 else None
    return {"areas": {a: {"east_m": float(c[0]), "north_m": float(c[1])} for a, c in centres.items()},
            "centre_separation_m": spread, "methods": out}


def group_breakdown(errors: dict, groups: list[str], order) -> dict:
    """Per method and image group (``groups``: one label per image; ``order``: the labels in
    the order to report them, an empty group left out): images and mean distance (m) and
    compass error (deg)."""
    groups_a = np.asarray(groups, dtype=object)
    out = {}
    for m, err in errors.items():
        g = groups_a[err["index"]]
        out[m] = {k: {"images": int(sel.sum()), "distance_mean_m": float(err["distance_m"][sel].mean()),
                      "compass_mean_deg": float(err["compass_deg"][sel].mean())}
                  for k in order if (sel := g == k).any()}
    return out


def landmark_breakdown(errors: dict, counts: list[int]) -> dict:
    """Per method, by the number of labelled landmarks in view (0, 1, 2 or more): images and
    mean distance (m) and compass error (deg). What a landmark method can know depends on it."""
    return group_breakdown(errors, ["0" if c == 0 else "1" if c == 1 else "2+" for c in counts], ("0", "1", "2+"))


AREA_CLASS_GROUPS = ("a class of one area only", "only classes of both areas", "no landmark")


def area_classes(root) -> dict[str, list[str]] | None:
    """Per class of a data set's ``landmarks.json`` (the simulator writes it), the areas that
    hold an instance of it; None where the set has no such file (a user's own photos)."""
    f = Path(root) / "landmarks.json"
    if not f.is_file():
        return None
    doc = json.loads(f.read_text())
    out: dict[str, set] = {c: set() for c in doc.get("classes", [])}
    for lm in doc.get("landmarks", []):
        out.setdefault(lm["cls"], set()).add(lm.get("area", ""))
    return {c: sorted(a) for c, a in out.items()}


def area_class_groups(gs: GeoSet, where: dict[str, list[str]]) -> list[str]:
    """Per image, which of :data:`AREA_CLASS_GROUPS` its labelled landmarks fall in, given the
    areas each class stands in (``where``, :func:`area_classes`): at least one class that only
    one area holds (the class names the area), only classes that both areas hold (the classes
    alone cannot tell the areas apart), or none in view."""
    out = []
    for s in gs.samples:
        names = {gs.classes[int(lab) - 1] for lab in s.labels}
        if not names:
            out.append(AREA_CLASS_GROUPS[2])
        elif any(len(where.get(c, [])) == 1 for c in names):
            out.append(AREA_CLASS_GROUPS[0])
        else:
            out.append(AREA_CLASS_GROUPS[1])
    return out


def evaluate_localization(suite: LocalizationSuite, gs: GeoSet, reference_kind: str = "truth", progress=None) -> dict:
    ref = reference(gs, suite.datum, reference_kind)
    per, seconds = run_suite(suite, gs, progress)
    methods, errors = score(per, ref)
    by_area = area_breakdown(errors, ref, [s.area for s in gs.samples])
    by_landmarks = landmark_breakdown(errors, [len(s.labels) for s in gs.samples])
    where = area_classes(gs.root)
    by_area_classes = ({"classes": where, "methods": group_breakdown(errors, area_class_groups(gs, where),
                                                                     AREA_CLASS_GROUPS)}
                       if where is not None and len(gs) else {})
    used = "truth" if reference_kind == "truth" and gs.has_truth else "geotag"
    notes = [f"{m}: not evaluated, {path.name} is not in {path.parent} (edge train localizer --method "
             f"{'ffnn' if m == 'frcnn_ffnn' else m} --data ... makes it)" for m, path in suite.missing.items()]
    if used == "geotag" and "edge_compass" in methods:
        notes.append("edge_compass takes the recorded compass that the geotag reference also holds: its "
                     "compass error against that reference is not independent")
    return {"data": str(gs.root), "split": gs.split, "images": len(gs), "reference": used, "notes": notes,
            "precision": suite.precision, "ms_per_image_all_methods": float(1e3 * np.mean(seconds)),
            "methods": methods, "by_area": by_area, "by_landmarks_in_view": by_landmarks,
            "by_area_classes_in_view": by_area_classes, "paper": PAPER_TABLE2, "_errors": errors, "_ref": ref}


def _fmt(v: float, key: str) -> str:
    if np.isnan(v):
        return "-"
    if key in ("latitude_deg", "longitude_deg"):
        return f"{v:.4e}"
    return f"{v:.4f}" if v < 1000 else f"{v:.1f}"


def format_table2(res: dict) -> str:
    """Table 2, one column per method, the paper's figures beside its three methods."""
    methods = [m for m in ALL_METHODS if m in res["methods"] and res["methods"][m].get("images")]
    cols = []
    for m in methods:
        cols.append((m, res["methods"][m]))
        if m in PAPER_TABLE2:
            cols.append((f"{m} (paper)", PAPER_TABLE2[m]))
    rows_def = [("Mean", "mean"), ("Min", "min"), ("Max", "max"), ("Standard error", "se"), ("Median", "median"),
                ("95th percentile", "p95")]
    keys = [("latitude_deg", "Latitude"), ("longitude_deg", "Longitude"), ("compass_deg", "Compass"),
            ("distance_m", "Distance (m)")]
    w0, w = 30, 16
    lines = [(f"Table 2 on {res['images']} {res['split']} images of {res['data']} (against the {res['reference']}; "
              f"{res['precision']} models)"), "",
             " " * w0 + "".join(f"{c[0]:>{w}}" for c in cols)]
    for label, stat in rows_def:
        for key, name in keys:
            cells = []
            for _, data in cols:
                v = data.get(key, {}).get(stat)
                cells.append(f"{_fmt(v, key) if v is not None else '':>{w}}")
            lines.append(f"{(label + ' ' + name):<{w0}}" + "".join(cells))
    lines.append(f"{'images with an estimate':<{w0}}" + "".join(
        f"{(str(d.get('images', '')) if 'images' in d else ''):>{w}}" for _, d in cols))
    lines.append("")
    for m in methods:
        u = res["methods"][m].get("uncertainty")
        if u:
            lines.append(f"{m}: {100 * u['position_within_1sigma']:.1f} % of position errors (per axis) and "
                         f"{100 * u['heading_within_1sigma']:.1f} % of heading errors within one stated sigma "
                         f"(mean sigma {u['mean_sigma_m']:.2f} m, {u['mean_sigma_heading_deg']:.2f} deg)")
    lines += res.get("notes", [])
    return "\n".join(lines)


def plot_localization(res: dict, out_dir, title: str = "") -> list:
    """cdf.png (distance and compass error CDFs of every method) and error-map.png (truth
    positions coloured by each method's distance error)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    errors, ref = res["_errors"], res["_ref"]
    methods = [m for m in ALL_METHODS if m in errors]
    if not methods:
        return []
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4.5))
    for m in methods:
        d = np.sort(errors[m]["distance_m"])
        c = np.sort(errors[m]["compass_deg"])
        y = np.arange(1, d.size + 1) / res["images"]
        ls = "--" if m in PAPER_NAMES else "-"
        ax.plot(d, y, ls, label=f"{m} (mean {d.mean():.1f} m)")
        bx.plot(c, y, ls, label=f"{m} (mean {c.mean():.1f}°)")
    for a, xl in ((ax, "distance error (m, haversine R = 6378.1 km)"), (bx, "compass error (deg, 0-180)")):
        a.set_xscale("log")
        a.set_xlabel(xl)
        a.set_ylabel("fraction of test images")
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=7, loc="lower right")
        a.set_ylim(0, 1)
    ax.axvline(3.0, color="grey", lw=0.6)
    ax.axvline(8.0, color="grey", lw=0.6)
    fig.suptitle(title or f"Localization errors, {res['images']} {res['split']} images ({res['precision']})")
    fig.tight_layout()
    cdf = out / "cdf.png"
    fig.savefig(cdf, dpi=110)
    plt.close(fig)

    cols = min(len(methods), 4)
    rows = int(np.ceil(len(methods) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.0 * rows), squeeze=False)
    for a in axes.ravel():
        a.set_visible(False)
    for a, m in zip(axes.ravel(), methods):
        a.set_visible(True)
        e = errors[m]
        idx = e["index"]
        a.scatter(ref["east"], ref["north"], s=4, c="lightgrey")
        sc = a.scatter(ref["east"][idx], ref["north"][idx], s=8, c=np.clip(e["distance_m"], 0.1, 200),
                       cmap="viridis", norm=matplotlib.colors.LogNorm(0.3, 200))
        a.set_title(f"{m}: mean {e['distance_m'].mean():.1f} m", fontsize=9)
        a.set_aspect("equal")
        a.set_xlabel("east (m)")
        a.set_ylabel("north (m)")
    fig.colorbar(sc, ax=axes.ravel().tolist(), label="distance error (m)", shrink=0.8)
    emap = out / "error-map.png"
    fig.savefig(emap, dpi=110)
    plt.close(fig)
    return [str(cdf), str(emap)]


def public(res: dict) -> dict:
    """The result without the per-image arrays (for JSON)."""
    return {k: v for k, v in res.items() if not k.startswith("_")}

