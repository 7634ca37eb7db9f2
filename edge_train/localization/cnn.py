"""Whole-image regression networks: the paper's 37-layer CNN and AlexNet with regression
layers, trained the way the paper trains them (SGD with momentum, 48 epochs, batch 64, initial
learning rate 1e-6 divided by 10 every 20 epochs, half mean squared error on the raw
latitude, longitude and magnetic compass in degrees).

Layer choices the paper leaves open (documented in the README):
- convolution strides and padding: conv 1 stride 2, conv 3 stride 2, the rest stride 1;
  5x5 and 3x3 kernels padded to keep the size, 4x4 padded by 1, 2x2 unpadded;
- filters 24, 32, 32, 48, 48, 64, 64, 64, 64, 64 and kernels 5, 5, 4, 3, 3, 3, 3, 2, 2, 2;
- the pools after conv 1, conv 3, conv 5 and conv 7;
- MATLAB's defaults elsewhere: 'zerocenter' input normalisation (the mean training image is
  subtracted inside the network), Glorot-uniform weights and zero biases, momentum 0.9,
  L2 regularisation 1e-4; shuffled every epoch.
Layer count: input 1 + 10 x (conv, batch norm, ReLU) + 4 pools + fully connected 3 + regression
output = 37.

The networks take RGB float 0..255, NCHW: 240x320 (CNN) or 227x227 (AlexNet, resized).
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn

from ..progress import log_line as _log
from ..progress import start_run
from .edge_cnn import augment, dataset_fx_320

CNN_CONVS = [  # (filters, kernel, stride, padding); a pool follows the conv of the same index in CNN_POOLS
    (24, 5, 2, 2), (32, 5, 1, 2), (32, 4, 2, 1), (48, 3, 1, 1), (48, 3, 1, 1),
    (64, 3, 1, 1), (64, 3, 1, 1), (64, 2, 1, 0), (64, 2, 1, 0), (64, 2, 1, 0)]
CNN_POOLS = {0: (3, 2, 1), 2: (3, 2, 1), 4: (2, 1, 0), 6: (2, 1, 0)}   # after conv i: (size, stride, pad)


class ZeroCenter(nn.Module):
    """MATLAB's 'zerocenter' input layer: subtracts the mean training image."""

    def __init__(self, mean_image: torch.Tensor):
        super().__init__()
        self.register_buffer("mean", mean_image.reshape(1, *mean_image.shape[-3:]).float())

    def forward(self, x):
        return x - self.mean


def _glorot(module: nn.Module) -> None:
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.Linear)):
            nn.init.xavier_uniform_(m.weight)
            nn.init.zeros_(m.bias)


class PaperCNN(nn.Module):
    """The paper's localization CNN (Figure 4): 10 x (conv, BN, ReLU), 4 max pools, FC 3."""

    input_hw = (240, 320)

    def __init__(self, mean_image: torch.Tensor | None = None, outputs: int = 3):
        super().__init__()
        mean_image = mean_image if mean_image is not None else torch.zeros(3, *self.input_hw)
        layers: list[nn.Module] = [ZeroCenter(mean_image)]
        c_in, h, w = 3, *self.input_hw
        for i, (c, k, s, p) in enumerate(CNN_CONVS):
            layers += [nn.Conv2d(c_in, c, k, s, p), nn.BatchNorm2d(c), nn.ReLU(inplace=True)]
            h, w = (h + 2 * p - k) // s + 1, (w + 2 * p - k) // s + 1
            if i in CNN_POOLS:
                ks, st, pd = CNN_POOLS[i]
                layers.append(nn.MaxPool2d(ks, st, pd))
                h, w = (h + 2 * pd - ks) // st + 1, (w + 2 * pd - ks) // st + 1
            c_in = c
        self.features = nn.Sequential(*layers)
        self.fc = nn.Linear(c_in * h * w, outputs)
        self.feature_shape = (c_in, h, w)
        _glorot(self)

    def forward(self, x):
        return self.fc(torch.flatten(self.features(x), 1))


class AlexNetRegression(nn.Module):
    """AlexNet (Krizhevsky et al. 2012, as MATLAB's ``alexnet``: grouped conv 2, 4, 5, local
    response normalisation) with fc8, softmax and the classification output replaced by a
    fully connected layer of 3 and a regression output. Trained from scratch (no weights can
    be fetched here)."""

    input_hw = (227, 227)

    def __init__(self, mean_image: torch.Tensor | None = None, outputs: int = 3):
        super().__init__()
        mean_image = mean_image if mean_image is not None else torch.zeros(3, *self.input_hw)
        self.features = nn.Sequential(
            ZeroCenter(mean_image),
            nn.Conv2d(3, 96, 11, 4), nn.ReLU(inplace=True), nn.LocalResponseNorm(5, 1e-4, 0.75, 1.0),
            nn.MaxPool2d(3, 2),
            nn.Conv2d(96, 256, 5, 1, 2, groups=2), nn.ReLU(inplace=True), nn.LocalResponseNorm(5, 1e-4, 0.75, 1.0),
            nn.MaxPool2d(3, 2),
            nn.Conv2d(256, 384, 3, 1, 1), nn.ReLU(inplace=True),
            nn.Conv2d(384, 384, 3, 1, 1, groups=2), nn.ReLU(inplace=True),
            nn.Conv2d(384, 256, 3, 1, 1, groups=2), nn.ReLU(inplace=True),
            nn.MaxPool2d(3, 2))
        self.head = nn.Sequential(
            nn.Linear(256 * 6 * 6, 4096), nn.ReLU(inplace=True), nn.Dropout(0.5),
            nn.Linear(4096, 4096), nn.ReLU(inplace=True), nn.Dropout(0.5),
            nn.Linear(4096, outputs))
        _glorot(self)

    def forward(self, x):
        return self.head(torch.flatten(self.features(x), 1))


ARCHITECTURES = {"cnn": PaperCNN, "alexnet": AlexNetRegression}


def load_image(path, hw: tuple[int, int]) -> np.ndarray:
    """RGB uint8 HxWx3 at the network's input size (resized without keeping the aspect, as
    MATLAB's augmentedImageDatastore does)."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise OSError(f"{path}: cannot read the image")
    if bgr.shape[:2] != tuple(hw):
        bgr = cv2.resize(bgr, (hw[1], hw[0]), interpolation=cv2.INTER_LINEAR)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def to_tensor(images: np.ndarray) -> torch.Tensor:
    """(N, H, W, 3) uint8 -> (N, 3, H, W) float 0..255."""
    return torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float()


@dataclass
class CNNTrainConfig:
    data: str
    arch: str = "cnn"
    work: str = "out/train/cnn-paper"
    epochs: int = 48
    batch: int = 64
    lr: float = 1e-6
    lr_drop_every: int = 20
    lr_drop: float = 0.1
    momentum: float = 0.9
    l2: float = 1e-4
    seed: int = 0
    threads: int = 2
    limit: int = 0                   # train on the first N images only (0: all)
    stop_after: int = 0              # stop after this many epochs in this call (0: run to the end)
    targets: list[str] = field(default_factory=lambda: ["latitude", "longitude", "compass_deg"])
    solver: str = "sgdm"             # "sgdm" (the paper's) or "adam" (MATLAB's other solver; L2 as weight decay)
    responses: str = "raw"           # "raw": degrees as recorded (the paper as written); "normalised":
    #                                  each response standardised by its training mean and standard
    #                                  deviation (MATLAB's documented advice), folded back at export
    compass: str = "degrees"         # "degrees": one output, the compass in degrees (the paper's FC 3);
    #                                  "sincos": two outputs, its sine and cosine (FC 4; normalised responses
    #                                  only), the degrees atan2 of them inside the graph, so 359 and 1 are near
    compass_weight: float = 1.0      # normalised responses only: the compass's standardising deviation divided
    #                                  by sqrt(w), so its share of the half-MSE is w times a position axis's
    augment: str = "none"            # "none" (the paper as written) or "yaw-shift": each training image
    #                                  jittered in brightness, contrast and saturation and shifted as a
    #                                  camera yawing in place would see it, the compass response turned by
    #                                  the same angle (edge_cnn.augment); MATLAB's imageDataAugmenter's
    #                                  translation, with the label kept exact


RESPONSES = ("raw", "normalised")
AUGMENTS = ("none", "yaw-shift")
RESUME_MUST_MATCH = ("data", "arch", "epochs", "batch", "lr", "lr_drop_every", "lr_drop", "momentum", "l2",
                     "seed", "limit", "responses", "solver", "augment", "compass_weight", "compass")
COMPASS_ENCODINGS = ("degrees", "sincos")
SOLVERS = ("sgdm", "adam")



class CNNTrainer:
    def __init__(self, cfg: CNNTrainConfig):
        from edge_tools.localization.dataset import load_geo_set
        self.cfg = cfg
        self.out = start_run(cfg.work, cfg.threads, cfg.seed)
        arch = ARCHITECTURES[cfg.arch]
        train = load_geo_set(cfg.data, "train")
        samples = train.samples[: cfg.limit] if cfg.limit else train.samples
        _log(self.out, f"loading {len(samples)} training images at {arch.input_hw[1]}x{arch.input_hw[0]}")
        self.images = np.stack([load_image(s.image, arch.input_hw) for s in samples])
        raw = np.array([[getattr(s, k) for k in cfg.targets] for s in samples], np.float64)
        if cfg.responses not in RESPONSES:
            raise ValueError(f"responses must be one of {RESPONSES}, not {cfg.responses!r}")
        if cfg.compass_weight != 1.0 and (cfg.responses != "normalised" or "compass_deg" not in cfg.targets
                                          or not cfg.compass_weight > 0):
            raise ValueError("compass_weight needs normalised responses with a compass target, and a weight above 0")
        if cfg.compass not in COMPASS_ENCODINGS:
            raise ValueError(f"compass must be one of {COMPASS_ENCODINGS}, not {cfg.compass!r}")
        if cfg.compass == "sincos" and (cfg.responses != "normalised" or cfg.targets[-1] != "compass_deg"):
            raise ValueError("compass sincos needs normalised responses and the compass as the last target")
        columns = encode_compass(raw, cfg.compass)
        if cfg.responses == "normalised":
            self.response_mean, self.response_std = columns.mean(axis=0), np.maximum(columns.std(axis=0), 1e-12)
            if cfg.compass == "sincos":           # the sine and cosine as they are: already of unit size
                self.response_mean[-2:], self.response_std[-2:] = 0.0, 1.0
            if cfg.compass_weight != 1.0:
                cols = [-2, -1] if cfg.compass == "sincos" else [cfg.targets.index("compass_deg")]
                self.response_std[cols] /= math.sqrt(cfg.compass_weight)
        else:
            self.response_mean, self.response_std = np.zeros(columns.shape[1]), np.ones(columns.shape[1])
        self.raw = raw
        self.targets = self.encode(raw)
        if cfg.augment not in AUGMENTS:
            raise ValueError(f"augment must be one of {AUGMENTS}, not {cfg.augment!r}")
        if cfg.augment != "none" and "compass_deg" not in cfg.targets:
            raise ValueError("augment yaw-shift turns the compass response: the targets must include compass_deg")
        self.fx_px = dataset_fx_320(cfg.data) * arch.input_hw[1] / 320.0   # at the network's input width
        mean = torch.from_numpy(self.images.mean(axis=0)).permute(2, 0, 1).float()
        self.model = arch(mean, outputs=self.targets.shape[1])
        if cfg.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, not {cfg.solver!r}")
        if cfg.solver == "adam":     # MATLAB's adam: beta 0.9 / 0.999, epsilon 1e-8
            self.opt = torch.optim.Adam(self.model.parameters(), lr=cfg.lr, betas=(0.9, 0.999), eps=1e-8,
                                        weight_decay=cfg.l2)
        else:
            self.opt = torch.optim.SGD(self.model.parameters(), lr=cfg.lr, momentum=cfg.momentum, weight_decay=cfg.l2)
        self.epoch = 0
        self.history: list[dict] = []
        self.elapsed_s = 0.0
        self._resume()

    def lr_at(self, epoch: int) -> float:
        return self.cfg.lr * self.cfg.lr_drop ** (epoch // self.cfg.lr_drop_every)

    def run(self) -> nn.Module:
        cfg = self.cfg
        rng = np.random.default_rng(cfg.seed + 7919 * self.epoch)
        n = len(self.images)
        per_epoch = max(n // cfg.batch, 1)           # MATLAB drops the last partial mini-batch
        done_here = 0
        while self.epoch < cfg.epochs:
            if cfg.stop_after and done_here >= cfg.stop_after:
                _log(self.out, f"stopping after {done_here} epochs (--stop-after); resume with the same command")
                break
            for g in self.opt.param_groups:
                g["lr"] = self.lr_at(self.epoch)
            self.model.train()
            order = rng.permutation(n)
            t0 = time.time()
            losses = []
            for it in range(per_epoch):
                idx = order[it * cfg.batch:(it + 1) * cfg.batch]
                x, t = self.batch(idx, rng)
                y = self.model(x)
                loss = 0.5 * ((y - t) ** 2).sum(dim=1).mean()     # MATLAB regressionLayer: half-MSE
                if not torch.isfinite(loss):
                    raise ValueError(f"epoch {self.epoch + 1}, iteration {it + 1}: the loss diverged "
                                     f"({loss.item()}); lower --lr (the last finished epoch's checkpoint is kept)")
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                self.opt.step()
                losses.append(loss.item())
            self.epoch += 1
            done_here += 1
            dt = time.time() - t0
            self.elapsed_s += dt
            rmse = np.sqrt(2 * np.mean(losses[-per_epoch:]) / len(cfg.targets))   # per output, training units
            self.history.append({"epoch": self.epoch, "lr": self.lr_at(self.epoch - 1), "loss": float(np.mean(losses)),
                                 "rmse": float(rmse), "seconds": dt})
            _log(self.out, f"epoch {self.epoch}/{cfg.epochs}  lr {self.lr_at(self.epoch - 1):.0e}  "
                           f"half-MSE {np.mean(losses):.4g}  ({dt:.0f} s, "
                           f"~{dt * (cfg.epochs - self.epoch) / 60:.0f} min left)")
            self.save()
        return self.model

    def batch(self, idx: np.ndarray, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """Images (N, 3, H, W) and training responses (N, outputs) of the samples ``idx``,
        augmented where the configuration says so."""
        if self.cfg.augment == "none":
            return to_tensor(self.images[idx]), torch.from_numpy(self.targets[idx])
        k = self.cfg.targets.index("compass_deg")
        images, raw = np.empty((len(idx), *self.images.shape[1:]), self.images.dtype), self.raw[idx].copy()
        for j, i in enumerate(idx):
            images[j], raw[j, k] = augment(self.images[i], float(self.raw[i, k]), rng, self.fx_px)
        return to_tensor(images), torch.from_numpy(self.encode(raw))

    def encode(self, raw: np.ndarray) -> np.ndarray:
        """Recorded responses (N, targets) in degrees -> the network's training responses."""
        return ((encode_compass(raw, self.cfg.compass) - self.response_mean) / self.response_std).astype(np.float32)

    @property
    def finished(self) -> bool:
        return self.epoch >= self.cfg.epochs

    def save(self):
        state = {"config": asdict(self.cfg), "epoch": self.epoch, "model": self.model.state_dict(),
                 "optimizer": self.opt.state_dict(), "history": self.history, "elapsed_s": self.elapsed_s,
                 "response_mean": self.response_mean.tolist(), "response_std": self.response_std.tolist()}
        tmp = self.out / "checkpoint.pt.tmp"
        torch.save(state, tmp)
        tmp.replace(self.out / "checkpoint.pt")
        self.write_curves()

    def _resume(self):
        path = self.out / "checkpoint.pt"
        if not path.is_file():
            return
        state = torch.load(path, map_location="cpu", weights_only=False)
        old = state["config"]
        defaults = asdict(CNNTrainConfig(data=""))           # keys added later: their defaults
        changed = [k for k in RESUME_MUST_MATCH if old.get(k, defaults[k]) != getattr(self.cfg, k)]
        if changed:
            raise ValueError(f"{path}: the checkpoint was trained with other settings ({', '.join(changed)}); "
                             f"use another --work folder or the same settings")
        if "response_mean" in state and not (np.allclose(state["response_mean"], self.response_mean, rtol=0, atol=1e-9)
                                             and np.allclose(state["response_std"], self.response_std, rtol=1e-9)):
            raise ValueError(f"{path}: the training responses' mean or deviation changed since the checkpoint "
                             f"(was the data set re-rendered?); use another --work folder")
        self.model.load_state_dict(state["model"])
        self.opt.load_state_dict(state["optimizer"])
        self.epoch, self.history, self.elapsed_s = state["epoch"], state["history"], state.get("elapsed_s", 0.0)
        _log(self.out, f"resumed from {path}: {self.epoch} of {self.cfg.epochs} epochs done")

    def write_curves(self):
        with open(self.out / "history.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=["epoch", "lr", "loss", "rmse", "seconds"])
            w.writeheader()
            w.writerows(self.history)
        units = "degrees²" if self.cfg.responses == "raw" else "normalised units²"
        plot_history(self.history, self.out / "curves.png",
                     f"{self.cfg.arch}, {self.cfg.solver} lr {self.cfg.lr:g}, {self.cfg.responses} responses"
                     + (f", {self.cfg.augment}" if self.cfg.augment != "none" else ""), units)


def plot_history(history, path: Path, title: str, units: str = "degrees²") -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot([h["epoch"] for h in history], [h["loss"] for h in history], "o-", ms=3)
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel(f"half mean squared error ({units})")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def predict(model: nn.Module, images: np.ndarray, batch: int = 32) -> np.ndarray:
    model.eval()
    out = []
    with torch.no_grad():
        for i in range(0, len(images), batch):
            out.append(model(to_tensor(images[i:i + batch])).numpy())
    return np.concatenate(out)


class WithResponseMean(nn.Module):
    """A network trained on standardised responses, giving degrees again: its last fully
    connected layer scaled by the responses' deviation (W' = diag(std) W, b' = std b), and the
    mean added in float64 after it (a mean of 139.5 deg folded into a float32 bias would round
    the longitude by metres). The output is float64 (ONNX: Cast, Add)."""

    def __init__(self, net: nn.Module, mean, std):
        super().__init__()
        last = [m for m in net.modules() if isinstance(m, nn.Linear)][-1]
        std64 = torch.as_tensor(std, dtype=torch.float64)
        with torch.no_grad():
            last.weight.copy_((last.weight.double() * std64[:, None]).float())
            last.bias.copy_((last.bias.double() * std64).float())
        self.net = net
        self.input_hw = net.input_hw
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float64))

    def forward(self, x):
        return self.net(x).double() + self.mean


def encode_compass(raw: np.ndarray, compass: str) -> np.ndarray:
    """Responses with the compass (the last column, degrees) as one column (``degrees``) or as
    its sine and cosine (``sincos``)."""
    if compass == "degrees":
        return np.asarray(raw, np.float64)
    c = np.radians(raw[:, -1])
    return np.c_[raw[:, :-1], np.sin(c), np.cos(c)]


class WithCompassAngle(nn.Module):
    """A network whose last two outputs are the compass's sine and cosine, giving degrees:
    the compass atan2 of them, 0..360 (computed in float32; the output keeps the network's dtype,
    float64 after :class:`WithResponseMean`)."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net
        self.input_hw = net.input_hw

    def forward(self, x):
        y = self.net(x)
        # float32 (ONNX Runtime has no double Atan; 1e-5 deg is far below the fit's error)
        deg = torch.remainder(torch.atan2(y[:, -2].float(), y[:, -1].float()) * (180.0 / math.pi), 360.0).to(y.dtype)
        return torch.cat([y[:, :-2], deg[:, None]], dim=1)


def load_cnn_checkpoint(path) -> tuple[nn.Module, dict]:
    """The trained network from a checkpoint, mapping RGB 0..255 to latitude, longitude and
    compass in degrees (normalised responses undone: :class:`WithResponseMean`; a sine and
    cosine compass turned to degrees: :class:`WithCompassAngle`). Reads the trainer's
    checkpoint (``work/checkpoint.pt``) and the shipped one (``models/checkpoints/``: the
    exported network's weights, the responses already folded in)."""
    state = torch.load(path, map_location="cpu", weights_only=False)
    cfg = state["config"]
    sincos = cfg.get("compass", "degrees") == "sincos"
    outputs = len(cfg["targets"]) + (1 if sincos else 0)
    normalised = cfg.get("responses", "raw") != "raw"
    model = ARCHITECTURES[cfg["arch"]](outputs=outputs)
    trainer = "response_mean" in state
    if trainer:
        model.load_state_dict(state["model"])
    if normalised:
        model = (WithResponseMean(model, state["response_mean"], state["response_std"]) if trainer else
                 WithResponseMean(model, np.zeros(outputs), np.ones(outputs)))      # the folded weights load below
    if sincos:
        model = WithCompassAngle(model)
    if not trainer:
        model.load_state_dict(state["model"])
    model.eval()
    return model, state
