"""The edge whole-image localizer: a compact CNN at 160x120 that regresses position in local
ENU metres, heading as (sin, cos), and its own uncertainty (log sigma of position per axis and
of heading).

Training: the means by a Huber loss (metres / ``pos_scale``, and the (sin, cos) error), the
sigmas by the Gaussian negative log-likelihood of the (detached) residuals, so hard examples
do not teach the means to give up. Augmentation: photometric jitter, noise, and a horizontal
shift of the image with the heading label turned by the angle the shift stands for
(atan(dx / fx)): a camera yawing in place, which keeps the label exact. A tenth of the training
images (hash of the name) is held out for model selection and for calibrating the sigmas.
"""

from __future__ import annotations

import csv
import hashlib
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from ..progress import log_line as _log
from ..progress import start_run

INPUT_HW = (120, 160)
MEAN, STD = 0.5, 0.25


def _block(c_in, c_out, stride):
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


class EdgeLocalizerCNN(nn.Module):
    """Input RGB float 0..255 (N, 3, 120, 160). Output (N, 7): east, north (normalised:
    (e - centre) / scale), sin, cos (unnormalised), log sigma east/north (in normalised units),
    log sigma heading (radians)."""

    def __init__(self, centre=(0.0, 0.0), scale: float = 100.0, width: int = 1):
        super().__init__()
        c = [24 * width, 48 * width, 96 * width, 128 * width]
        self.register_buffer("centre", torch.tensor(centre, dtype=torch.float32))
        self.register_buffer("scale", torch.tensor(float(scale)))
        self.features = nn.Sequential(
            _block(3, c[0], 2), _block(c[0], c[0], 1),
            _block(c[0], c[1], 2), _block(c[1], c[1], 1),
            _block(c[1], c[2], 2), _block(c[2], c[2], 1),
            _block(c[2], c[3], 2), _block(c[3], c[3], 1))
        self.head = nn.Sequential(nn.Flatten(), nn.Dropout(0.3), nn.Linear(c[3] * 8 * 10, 256), nn.ReLU(inplace=True),
                                  nn.Linear(256, 7))

    def forward(self, x):
        return self.head(self.features((x / 255.0 - MEAN) / STD))

    def decode(self, y: torch.Tensor):
        """Metres east, north, heading deg (true), sigma m (per axis), sigma heading deg."""
        en = y[:, :2] * self.scale + self.centre
        deg = 180.0 / math.pi                   # (no rad2deg in ONNX opset 17)
        hd = torch.remainder(torch.atan2(y[:, 2], y[:, 3]) * deg, 360.0)
        sig = torch.exp(y[:, 4:6].clamp(-8.0, 3.0)).mean(dim=1) * self.scale     # as in training
        sh = torch.exp(y[:, 6].clamp(-8.0, 2.0)) * deg
        return en, hd, sig, sh


class ExportLocalizer(nn.Module):
    """The graph that ships: image -> (N, 5) east m, north m, heading deg true, sigma m,
    sigma heading deg (before calibration; the manifest holds the calibration factors)."""

    def __init__(self, net: EdgeLocalizerCNN):
        super().__init__()
        self.net = net

    def forward(self, x):
        en, hd, sig, sh = self.net.decode(self.net(x))
        return torch.cat([en, hd[:, None], sig[:, None], sh[:, None]], dim=1)


def load_small(path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise OSError(f"{path}: cannot read the image")
    small = cv2.resize(bgr, (INPUT_HW[1], INPUT_HW[0]), interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(small, cv2.COLOR_BGR2RGB)


def yaw_shift(rgb: np.ndarray, heading_deg: float, dx_px: float, dy_px: float, fx_px: float):
    """The image shifted by (dx, dy) px and the heading of a camera that turned to see it so:
    content moving right by dx means the camera turned left by atan(dx / fx) (exact at the
    image centre, a fraction of a degree off at the edges for shifts of a few percent)."""
    m = np.array([[1, 0, dx_px], [0, 1, dy_px]], np.float32)
    out = cv2.warpAffine(rgb, m, (rgb.shape[1], rgb.shape[0]), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out, (heading_deg - math.degrees(math.atan2(dx_px, fx_px))) % 360.0


def dataset_fx_320(data) -> float:
    """The data set's focal length in pixels at a 320 px wide image (its ``dataset.json``
    camera; the simulated C920's 228.5 px where none is recorded)."""
    import json
    meta = Path(data) / "dataset.json"
    if meta.is_file():
        cam = json.loads(meta.read_text()).get("camera", {})
        if "fx" in cam:
            return float(cam["fx"]) * 320.0 / float(cam.get("width", 320))
    return 228.5


def augment(rgb: np.ndarray, heading_deg: float, rng: np.random.Generator, fx_px: float, max_shift_px: float = 16.0):
    """Photometric jitter, noise and a yaw-equivalent horizontal shift (heading follows)."""
    img = rgb.astype(np.float32)
    img = img * rng.uniform(0.7, 1.3) + rng.uniform(-25, 25)
    grey = img.mean(axis=2, keepdims=True)
    img = grey + (img - grey) * rng.uniform(0.7, 1.3)
    img, heading = yaw_shift(img, heading_deg, rng.uniform(-max_shift_px, max_shift_px), rng.uniform(-4, 4), fx_px)
    if rng.random() < 0.3:
        img = img + rng.normal(0, rng.uniform(2, 8), img.shape)
    return np.clip(img, 0, 255).astype(np.uint8), heading


@dataclass
class EdgeCNNConfig:
    data: str
    work: str = "out/train/edge-cnn"
    epochs: int = 60
    batch: int = 32
    lr: float = 2e-3
    weight_decay: float = 1e-4
    pos_scale_m: float = 100.0
    huber_m: float = 2.0
    seed: int = 0
    threads: int = 2
    labels: str = "truth"           # or "geotag": train on the recorded geotags
    val_fraction: float = 0.1
    stop_after: int = 0


RESUME_MUST_MATCH = ("data", "epochs", "batch", "lr", "weight_decay", "pos_scale_m", "huber_m", "seed", "labels",
                     "val_fraction")



def name_hash(name: str) -> float:
    """The SHA-1 of a file name's stem as a number in [0, 1] (what :func:`hash_split` cuts)."""
    return int(hashlib.sha1(Path(name).stem.encode()).hexdigest()[:8], 16) / 0xFFFFFFFF


def split_train_val(samples, val_fraction: float):
    """Validation: the training images whose name hash lies in the lowest ``val_fraction``;
    where the training images are themselves what that hash left after the test split (no
    ``splits/``: every hash >= 0.2), the band just above it instead."""
    hashes = [name_hash(s.image.name) for s in samples]
    low = min(hashes) if hashes else 0.0
    start = 0.0 if low < val_fraction else low
    train, val = [], []
    for s, h in zip(samples, hashes):
        (val if start <= h < start + val_fraction else train).append(s)
    return train, val


def targets_of(samples, labels: str, datum, declination: float) -> np.ndarray:
    """(n, 3): east m, north m, true heading deg."""
    if labels == "truth":
        return np.array([[s.east_m, s.north_m, s.true_heading_deg] for s in samples], np.float64)
    from edge.geodesy import geodetic_to_enu
    out = []
    for s in samples:
        e, n, _ = geodetic_to_enu(s.latitude, s.longitude, datum.alt_m, datum)
        out.append([float(e), float(n), (s.compass_deg + declination) % 360.0])
    return np.array(out, np.float64)


class EdgeCNNTrainer:
    def __init__(self, cfg: EdgeCNNConfig):
        from edge_tools.localization.dataset import load_geo_set
        self.cfg = cfg
        self.out = start_run(cfg.work, cfg.threads, cfg.seed)
        gs = load_geo_set(cfg.data, "train")
        self.geo = gs
        tr, va = split_train_val(gs.samples, cfg.val_fraction)
        _log(self.out, f"loading {len(tr)} training + {len(va)} validation images at {INPUT_HW[1]}x{INPUT_HW[0]}")
        self.x_tr = np.stack([load_small(s.image) for s in tr])
        self.x_va = np.stack([load_small(s.image) for s in va])
        self.y_tr = targets_of(tr, cfg.labels, gs.datum, gs.declination_deg)
        self.y_va = targets_of(va, cfg.labels, gs.datum, gs.declination_deg)
        self.val_names = [s.image.name for s in va]
        centre = tuple(float(v) for v in self.y_tr[:, :2].mean(axis=0))
        self.model = EdgeLocalizerCNN(centre, cfg.pos_scale_m)
        self.fx_small = dataset_fx_320(cfg.data) * INPUT_HW[1] / 320.0
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.epoch, self.history, self.elapsed_s, self.best = 0, [], 0.0, None
        self._resume()

    def _lr(self, it: int, total: int) -> float:
        warm = 100
        if it < warm:
            return self.cfg.lr * (it + 1) / warm
        return 0.5 * self.cfg.lr * (1 + math.cos(math.pi * (it - warm) / max(total - warm, 1)))

    def loss(self, y: torch.Tensor, t: torch.Tensor):
        m = self.model
        t_en = (t[:, :2] - m.centre) / m.scale
        rad = torch.deg2rad(t[:, 2])
        t_sc = torch.stack([torch.sin(rad), torch.cos(rad)], 1)
        huber = self.cfg.huber_m / self.cfg.pos_scale_m
        l_pos = F.huber_loss(y[:, :2], t_en, delta=huber, reduction="none").sum(1) / huber
        l_head = F.huber_loss(y[:, 2:4], t_sc, delta=0.05, reduction="none").sum(1) / 0.05
        # uncertainty heads on detached residuals
        r_pos = (y[:, :2].detach() - t_en)
        ls = y[:, 4:6].clamp(-8, 3)
        nll_pos = (0.5 * r_pos ** 2 * torch.exp(-2 * ls) + ls).sum(1)
        pred = torch.atan2(y[:, 2].detach(), y[:, 3].detach())
        dpsi = torch.atan2(torch.sin(pred - rad), torch.cos(pred - rad))
        lh = y[:, 6].clamp(-8, 2)
        nll_head = 0.5 * dpsi ** 2 * torch.exp(-2 * lh) + lh
        return (l_pos + l_head).mean() + 0.1 * (nll_pos + nll_head).mean(), l_pos.mean().item(), l_head.mean().item()

    def evaluate(self, x: np.ndarray, y: np.ndarray) -> dict:
        out = predict_raw(self.model, x)
        err = np.hypot(out[:, 0] - y[:, 0], out[:, 1] - y[:, 1])
        herr = np.abs((out[:, 2] - y[:, 2] + 180) % 360 - 180)
        return {"mean_m": float(err.mean()), "median_m": float(np.median(err)), "p95_m": float(np.percentile(err, 95)),
                "heading_mean_deg": float(herr.mean())}

    def run(self) -> EdgeLocalizerCNN:
        cfg = self.cfg
        n = len(self.x_tr)
        per_epoch = max(n // cfg.batch, 1)
        total = per_epoch * cfg.epochs
        rng = np.random.default_rng(cfg.seed + 104729 * self.epoch)
        done_here = 0
        while self.epoch < cfg.epochs:
            if cfg.stop_after and done_here >= cfg.stop_after:
                _log(self.out, f"stopping after {done_here} epochs (--stop-after); resume with the same command")
                break
            self.model.train()
            t0 = time.time()
            order = rng.permutation(n)
            lp, lh = [], []
            for it in range(per_epoch):
                for g in self.opt.param_groups:
                    g["lr"] = self._lr(self.epoch * per_epoch + it, total)
                idx = order[it * cfg.batch:(it + 1) * cfg.batch]
                xs, ts = [], []
                for i in idx:
                    img, h = augment(self.x_tr[i], self.y_tr[i, 2], rng, self.fx_small)
                    xs.append(img)
                    ts.append((self.y_tr[i, 0], self.y_tr[i, 1], h))
                x = torch.from_numpy(np.stack(xs)).permute(0, 3, 1, 2).float()
                t = torch.tensor(np.array(ts), dtype=torch.float32)
                loss, a, b = self.loss(self.model(x), t)
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                self.opt.step()
                lp.append(a)
                lh.append(b)
            self.epoch += 1
            done_here += 1
            dt = time.time() - t0
            self.elapsed_s += dt
            ev = self.evaluate(self.x_va, self.y_va)
            row = {"epoch": self.epoch, "loss_pos": float(np.mean(lp)), "loss_heading": float(np.mean(lh)),
                   **{f"val_{k}": v for k, v in ev.items()}, "seconds": dt}
            self.history.append(row)
            is_best = self.best is None or ev["mean_m"] < self.best["val_mean_m"]
            if is_best:
                self.best = row
            _log(self.out, f"epoch {self.epoch}/{cfg.epochs}  loss pos {row['loss_pos']:.3f} heading "
                           f"{row['loss_heading']:.3f}  val mean {ev['mean_m']:.2f} m  p95 {ev['p95_m']:.2f} m  "
                           f"heading {ev['heading_mean_deg']:.2f} deg{'  (best)' if is_best else ''}  ({dt:.0f} s)")
            self.save(is_best)
        return self.model

    @property
    def finished(self) -> bool:
        return self.epoch >= self.cfg.epochs

    def save(self, is_best: bool):
        state = {"config": asdict(self.cfg), "epoch": self.epoch, "model": self.model.state_dict(),
                 "optimizer": self.opt.state_dict(), "history": self.history, "elapsed_s": self.elapsed_s,
                 "best": self.best, "centre": self.model.centre.tolist(), "scale": float(self.model.scale)}
        tmp = self.out / "checkpoint.pt.tmp"
        torch.save(state, tmp)
        tmp.replace(self.out / "checkpoint.pt")
        if is_best:
            torch.save({"config": asdict(self.cfg), "epoch": self.epoch, "model": self.model.state_dict(),
                        "centre": self.model.centre.tolist(), "scale": float(self.model.scale)}, self.out / "best.pt")
        with open(self.out / "history.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(self.history[0]))
            w.writeheader()
            w.writerows(self.history)
        plot_edge_history(self.history, self.out / "curves.png")

    def _resume(self):
        path = self.out / "checkpoint.pt"
        if not path.is_file():
            return
        state = torch.load(path, map_location="cpu", weights_only=False)
        changed = [k for k in RESUME_MUST_MATCH if state["config"].get(k) != getattr(self.cfg, k)]
        if changed:
            raise ValueError(f"{path}: trained with other settings ({', '.join(changed)}); use another --work folder")
        self.model.load_state_dict(state["model"])
        self.opt.load_state_dict(state["optimizer"])
        self.epoch, self.history = state["epoch"], state["history"]
        self.elapsed_s, self.best = state.get("elapsed_s", 0.0), state.get("best")
        _log(self.out, f"resumed from {path}: {self.epoch} of {self.cfg.epochs} epochs done")


def predict_raw(model: EdgeLocalizerCNN, images: np.ndarray, batch: int = 64) -> np.ndarray:
    """(n, 5): east m, north m, heading deg, sigma m, sigma heading deg (uncalibrated)."""
    model.eval()
    exp = ExportLocalizer(model)
    out = []
    with torch.no_grad():
        for i in range(0, len(images), batch):
            x = torch.from_numpy(np.ascontiguousarray(images[i:i + batch])).permute(0, 3, 1, 2).float()
            out.append(exp(x).numpy())
    return np.concatenate(out).astype(np.float64)


def load_edge_cnn(path) -> EdgeLocalizerCNN:
    state = torch.load(path, map_location="cpu", weights_only=False)
    model = EdgeLocalizerCNN(tuple(state["centre"]), state["scale"])
    model.load_state_dict(state["model"])
    model.eval()
    return model


def plot_edge_history(history, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4))
    ep = [h["epoch"] for h in history]
    ax.plot(ep, [h["loss_pos"] for h in history], label="position (Huber)")
    ax.plot(ep, [h["loss_heading"] for h in history], label="heading (Huber)")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.legend()
    bx.plot(ep, [h["val_mean_m"] for h in history], label="mean (m)")
    bx.plot(ep, [h["val_p95_m"] for h in history], label="p95 (m)")
    bx.plot(ep, [h["val_heading_mean_deg"] for h in history], label="heading mean (deg)")
    bx.set_yscale("log")
    bx.set_xlabel("epoch")
    bx.set_title("validation (held-out tenth of train)")
    bx.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
