"""Training the paper's FFNN localizer: labelled boxes of the training images in, recorded
geotags (latitude, longitude, magnetic compass, degrees) out, Bayesian regularisation.

Labelled boxes carry no score, so where a class has more than two instances in an image the
two largest boxes fill its slots (the nearest, which a detector scores highest)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from edge.detection.selection import top_two_per_class

from .ffnn import FFNN, MapMinMax


def labelled_inputs(samples, num_classes: int) -> np.ndarray:
    """(n, num_classes * 8) paper inputs from labelled boxes (largest two per class)."""
    rows = []
    for s in samples:
        area = (s.boxes[:, 2] - s.boxes[:, 0]) * (s.boxes[:, 3] - s.boxes[:, 1]) if len(s.boxes) else np.zeros(0)
        rows.append(top_two_per_class(s.boxes, area, s.labels, num_classes))
    return np.array(rows, np.float64).reshape(len(samples), -1)


def geotag_targets(samples) -> np.ndarray:
    return np.array([[s.latitude, s.longitude, s.compass_deg] for s in samples], np.float64)


def train_paper_ffnn(data, work, *, epochs: int = 1000, seed: int = 0, hidden: int = 48, progress=print) -> dict:
    """Trains and saves ``work/ffnn.npz`` (weights, scalings, trainbr state) and
    ``work/trainbr.csv``; returns a summary."""
    from edge_tools.localization.dataset import load_geo_set
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    gs = load_geo_set(data, "train")
    x = labelled_inputs(gs.samples, len(gs.classes))
    t = geotag_targets(gs.samples)
    xs, ts = MapMinMax.fit(x), MapMinMax.fit(t)
    net = FFNN(x.shape[1], hidden, t.shape[1])
    t0 = time.time()
    with open(work / "train.log", "a") as log:

        def report(st):
            if st.epoch == 1 or st.epoch % 10 == 0:
                msg = (f"trainbr epoch {st.epoch}/{epochs}  SSE {st.sse:.4g}  SSW {st.ssw:.4g}  "
                       f"gamma {st.gamma:.1f} of {net.n_params}  mu {st.mu:.1e}  ({time.time() - t0:.0f} s)")
                progress(msg)
                log.write(msg + "\n")
                log.flush()

        progress(f"FFNN {x.shape[1]}-{hidden}-{t.shape[1]} on {len(x)} labelled training images, "
                 f"{net.n_params} parameters, trainbr up to {epochs} epochs")
        st = net.fit(xs.apply(x), ts.apply(t), epochs=epochs, seed=seed, progress=report)
        progress(f"trainbr stopped: {st.stop} at epoch {st.epoch}; effective parameters {st.gamma:.1f}")
        log.write(f"stopped: {st.stop} at epoch {st.epoch}\n")
    np.savez(work / "ffnn.npz", w=net.w, inputs=net.i, hidden=net.h, outputs=net.o,
             x_min=xs.xmin, x_gain=xs.gain, t_min=ts.xmin, t_gain=ts.gain)
    with open(work / "trainbr.csv", "w") as fh:
        keys = ["epoch", "sse", "ssw", "alpha", "beta", "gamma", "mu"]
        fh.write(",".join(keys) + "\n")
        fh.writelines(",".join(f"{h[k]:.8g}" for k in keys) + "\n" for h in st.history)
    summary = {"epochs_run": st.epoch, "stop": st.stop, "gamma": st.gamma, "n_params": net.n_params,
               "alpha": st.alpha, "beta": st.beta, "sse": st.sse, "seconds": time.time() - t0,
               "train_images": len(x), "epochs_requested": epochs, "data": str(data), "seed": seed}
    (work / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def finished_run(work, data, epochs: int, seed: int) -> dict | None:
    """The summary of a finished run in ``work`` with these settings, or None (train again)."""
    f = Path(work) / "summary.json"
    if not f.is_file() or not (Path(work) / "ffnn.npz").is_file():
        return None
    s = json.loads(f.read_text())
    same = s.get("epochs_requested", s.get("epochs_run")) == epochs and s.get("seed", 0) == seed and \
        Path(s.get("data", data)).resolve() == Path(data).resolve()
    return s if same else None


def load_paper_ffnn(path) -> tuple[FFNN, MapMinMax, MapMinMax]:
    with np.load(path) as z:
        net = FFNN(int(z["inputs"]), int(z["hidden"]), int(z["outputs"]))
        net.w = z["w"]
        return net, MapMinMax(z["x_min"], z["x_gain"]), MapMinMax(z["t_min"], z["t_gain"])
