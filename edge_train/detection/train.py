"""Training: approximate joint training (the ``edge`` default) or the four alternating steps of
the original Faster R-CNN (the ``paper`` preset), with progress, a log, curves and resume.

The checkpoint (``<out>/checkpoint.pt``) is written at the end of every epoch and holds
everything needed to go on: the models, the optimiser, the stage and epoch, the history.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from edge_tools.detection.datasets import load_detection_set

from ..progress import log_line as _log
from .data import CachedImages, batches, repeat_factors
from .evaluate import evaluate_model
from .model import FasterRCNN, preset_config

# The alternating steps of Ren et al. (2015), section 3.2: (name, which model, what trains).
STEPS = (
    ("1-rpn", "A", "rpn"),                        # backbone A + RPN
    ("2-fast-rcnn", "B", "roi"),                  # backbone B + RoI heads, on A's proposals
    ("3-rpn-shared", "B", "rpn-head"),            # RPN head only, on B's fixed backbone
    ("4-fast-rcnn-shared", "B", "roi-head"),      # RoI heads only, on the final RPN
)


# A run resumes only with the settings it started with (threads and stop_after may change).
RESUME_MUST_MATCH = ("preset", "data", "schedule", "epochs", "step_epochs", "lr", "batch_size", "seed", "limit",
                     "split_file", "width", "height", "zoom", "flip", "balance")


@dataclass
class TrainConfig:
    preset: str = "edge"
    data: str = ""
    out: str = ""
    schedule: str = ""                 # "joint" or "alternating"; default by preset
    epochs: int = 0                    # joint: epochs; alternating: epochs per step (0: preset default)
    lr: float = 0.0                    # 0: preset default
    batch_size: int = 4
    seed: int = 0
    threads: int = 2
    limit: int = 0                     # use only this many training images (0: all), for tests
    split_file: str | None = None
    width: int = 0                     # input size; 0: the preset's 320 x 240
    height: int = 0
    zoom: float = 0.25
    flip: bool = False                 # left-right mirrors (not for the simulator's text and logos)
    balance: float = 0.0               # repeat-factor sampling threshold (0: off): rare classes' images repeat
    eval_images: int = 100             # held-out images scored after each epoch (monitoring only)
    step_epochs: list[int] = field(default_factory=list)
    stop_after: int = 0                # end this run after N epochs (0: train to the end); rerun resumes
    checkpoint_every: int = 50         # also checkpoint every N iterations within an epoch (0: at its end only)

    def resolved(self) -> "TrainConfig":
        c = copy.deepcopy(self)
        if not c.schedule:
            c.schedule = "alternating" if c.preset == "paper" else "joint"
        if c.schedule not in ("joint", "alternating"):
            raise ValueError("schedule must be joint or alternating")
        if not c.lr:
            c.lr = 1e-4 if c.preset == "paper" else 2e-3
        if not c.epochs:
            c.epochs = 20 if c.preset == "paper" else 12
        if c.schedule == "alternating" and not c.step_epochs:
            c.step_epochs = [c.epochs] * 4
        c.width = c.width or 320
        c.height = c.height or 240
        return c



class Trainer:
    def __init__(self, cfg: TrainConfig):
        self.cfg = cfg.resolved()
        self.out = Path(self.cfg.out)
        self.out.mkdir(parents=True, exist_ok=True)
        torch.set_num_threads(self.cfg.threads)
        torch.manual_seed(self.cfg.seed)
        train = load_detection_set(self.cfg.data, "train", split_file=self.cfg.split_file)
        if self.cfg.limit:
            train.samples = train.samples[: self.cfg.limit]
        self.classes = train.classes
        try:
            held = load_detection_set(self.cfg.data, "test", classes=self.classes, split_file=self.cfg.split_file)
            held.samples = held.samples[: self.cfg.eval_images]
        except ValueError:
            held = None
        self.held = held
        self.det_cfg = preset_config(self.cfg.preset, self.classes, self.cfg.width, self.cfg.height)
        _log(self.out, f"training {self.cfg.preset} ({self.cfg.schedule}) on {len(train)} images of {self.cfg.data}; "
                       f"classes {self.classes}")
        self.cache = CachedImages(train, self.cfg.width, self.cfg.height, progress=lambda m: _log(self.out, m))
        self.repeats = repeat_factors(self.cache.labels, self.cfg.balance)
        if self.cfg.balance:
            _log(self.out, f"repeat-factor sampling (threshold {self.cfg.balance:g}): {int(self.repeats.sum())} "
                           f"images an epoch from {len(self.cache)}; repeats {dict(sorted(Counter(self.repeats.tolist()).items()))}")
        self.models = {"A": FasterRCNN(self.det_cfg), "B": FasterRCNN(self.det_cfg)}
        self.stage, self.epoch, self.history, self.evals = 0, 0, [], []
        self.iteration = 0                 # batches of the current epoch already trained (mid-epoch resume)
        self.epoch_rng = None              # the data order's generator state when the epoch began
        self.elapsed_s = 0.0               # training time over all sessions (s), without evaluation
        self.optimizer = None
        self.rng = np.random.default_rng(self.cfg.seed)
        self._resume()

    # -- what each stage trains ------------------------------------------------------------
    def stages(self):
        if self.cfg.schedule == "joint":
            return [("joint", "B", "all", self.cfg.epochs)]
        return [(name, m, what, e) for (name, m, what), e in zip(STEPS, self.cfg.step_epochs)]

    def _params(self, what: str, model: FasterRCNN):
        if what in ("all",):
            return list(model.parameters())
        if what == "rpn":
            return list(model.backbone.parameters()) + list(model.rpn.parameters())
        if what == "roi":
            return list(model.backbone.parameters()) + list(model.roi_heads.parameters())
        if what == "rpn-head":
            return list(model.rpn.parameters())
        if what == "roi-head":
            return list(model.roi_heads.parameters())
        raise ValueError(what)

    def _begin_stage(self, index: int):
        name, which, what, epochs = self.stages()[index]
        model = self.models[which]
        if name == "3-rpn-shared" and self.epoch == 0 and self.iteration == 0:   # the RPN's own layers continue from step 1
            model.rpn.load_state_dict(self.models["A"].rpn.state_dict())
        for p in model.parameters():
            p.requires_grad_(False)
        params = self._params(what, model)
        for p in params:
            p.requires_grad_(True)
        self.optimizer = torch.optim.AdamW(params, lr=self.cfg.lr, weight_decay=1e-4)
        return name, model, what, epochs

    def _lr(self, stage_epochs: int, it: int, per_epoch: int) -> float:
        total = max(stage_epochs * per_epoch, 1)
        warm = min(200, total // 10)
        if it < warm:
            return self.cfg.lr * (it + 1) / warm
        return self.cfg.lr * 0.5 * (1 + math.cos(math.pi * (it - warm) / max(total - warm, 1)))

    def _losses(self, name, model, what, images, targets):
        size = model.image_size
        frozen_backbone = what in ("rpn-head", "roi-head")
        if frozen_backbone:
            with torch.no_grad():
                features = model.backbone(images)
        else:
            features = model.backbone(images)
        losses = {}
        if what in ("all", "rpn", "rpn-head"):
            proposals, rpn_losses = model.rpn(features, size, targets)
            losses.update(rpn_losses)
        if what in ("all", "roi", "roi-head"):
            if what == "roi":                  # step 2: the detector learns on step 1's proposals
                proposals = self.models["A"].propose(images)
            elif what == "roi-head":
                with torch.no_grad():
                    proposals = model.rpn(features, size)[0]
            losses.update(model.roi_heads.loss(features, proposals, targets))
        return losses

    # -- the loop --------------------------------------------------------------------------
    def run(self) -> FasterRCNN | None:
        """Trains to the end and returns the final model (eval mode); or, with ``stop_after``,
        returns None once that many epochs are done (the checkpoint holds them)."""
        stages = self.stages()
        done_this_run = 0
        per_epoch = math.ceil(int(self.repeats.sum()) / self.cfg.batch_size)
        while self.stage < len(stages):
            name, model, what, epochs = self._begin_stage(self.stage)
            if self._pending_optimizer is not None:
                self.optimizer.load_state_dict(self._pending_optimizer)
                self._pending_optimizer = None
            if name == "2-fast-rcnn":
                self.models["A"].eval()
            while self.epoch < epochs:
                model.train()
                if what in ("rpn-head", "roi-head"):
                    model.backbone.eval()              # batch-norm statistics stay as they are
                t0 = time.time()
                sums: dict[str, float] = {}
                skip = self.iteration                  # resumed within this epoch: its first batches are done
                if skip:                               # (the torch RNG is the checkpoint's: skipping draws none)
                    self.rng.bit_generator.state = self.epoch_rng
                else:
                    self.epoch_rng = copy.deepcopy(self.rng.bit_generator.state)
                done_here = 0
                t_rate = time.time()                   # the rate's clock (t0 restarts at each checkpoint)
                for i, (images, targets) in enumerate(batches(self.cache, self.cfg.batch_size, self.det_cfg.mean,
                                                              self.det_cfg.std, self.rng, zoom=self.cfg.zoom,
                                                              flip=self.cfg.flip, repeats=self.repeats)):
                    if i < skip:                       # the same draws as before, so the same order
                        if i + 1 == skip:
                            _log(self.out, f"[{name} epoch {self.epoch + 1}/{epochs}] resuming at batch {skip + 1}")
                        continue
                    lr = self._lr(epochs, self.epoch * per_epoch + i, per_epoch)
                    for g in self.optimizer.param_groups:
                        g["lr"] = lr
                    losses = self._losses(name, model, what, images, targets)
                    total = sum(losses.values())
                    self.optimizer.zero_grad(set_to_none=True)
                    total.backward()
                    torch.nn.utils.clip_grad_norm_([p for g in self.optimizer.param_groups for p in g["params"]], 10.0)
                    self.optimizer.step()
                    row = {"stage": name, "epoch": self.epoch + 1, "iteration": i + 1, "lr": lr,
                           "loss": float(total.detach()), **{k: float(v.detach()) for k, v in losses.items()}}
                    self.history.append(row)
                    for k, v in losses.items():
                        sums[k] = sums.get(k, 0.0) + float(v.detach())
                    done_here += 1
                    if (i + 1) % 25 == 0 or i + 1 == per_epoch:
                        rate = done_here / max(time.time() - t_rate, 1e-9)
                        eta = (per_epoch - i - 1) / rate
                        parts = " ".join(f"{k} {sums[k] / done_here:.4f}" for k in sums)
                        _log(self.out, f"[{name} epoch {self.epoch + 1}/{epochs}] {i + 1}/{per_epoch} "
                                       f"{rate * self.cfg.batch_size:.1f} img/s, {eta:.0f} s left; {parts}")
                    if self.cfg.checkpoint_every and (i + 1) % self.cfg.checkpoint_every == 0 and i + 1 < per_epoch:
                        self.iteration = i + 1
                        self.elapsed_s += time.time() - t0
                        t0 = time.time()
                        self.save()
                self.elapsed_s += time.time() - t0
                self.iteration = 0
                self.epoch += 1
                if what in ("all", "roi-head") or (name == "2-fast-rcnn"):
                    self._evaluate(name, model)
                self.save()
                self.write_curves()
                done_this_run += 1
                if self.cfg.stop_after and done_this_run >= self.cfg.stop_after and \
                        (self.epoch < epochs or self.stage + 1 < len(stages)):
                    if self.epoch >= epochs:
                        self.stage, self.epoch = self.stage + 1, 0
                        self.save()
                    _log(self.out, f"stopped after {done_this_run} epochs as asked; rerun to resume")
                    return None
            self.stage += 1
            self.epoch = 0
            self.save()
        final = self.models["B"]
        final.eval()
        return final

    def _evaluate(self, name: str, model: FasterRCNN):
        if self.held is None or not self.cfg.eval_images:
            return
        if name == "2-fast-rcnn":             # step 2's detector runs on step 1's proposals
            return
        t = time.time()
        res = evaluate_model(model, self.held)
        self.evals.append({"stage": name, "epoch": self.epoch, "map50": res["map50"], "map70": res["map70"],
                           "iteration": len(self.history)})
        _log(self.out, f"  held-out mAP on {len(self.held)} images (monitoring, not used to choose): "
                       f"{res['map50']:.3f} @0.5, {res['map70']:.3f} @0.7 ({time.time() - t:.0f} s)")

    # -- checkpoints -----------------------------------------------------------------------
    def save(self):
        state = {"train": asdict(self.cfg), "detector": self.det_cfg.to_dict(), "stage": self.stage,
                 "epoch": self.epoch, "models": {k: m.state_dict() for k, m in self.models.items()},
                 "optimizer": self.optimizer.state_dict() if self.optimizer else None,
                 "history": self.history, "evals": self.evals, "elapsed_s": self.elapsed_s, "rng": self.rng.bit_generator.state,
                 "iteration": self.iteration, "epoch_rng": self.epoch_rng,
                 "torch_rng": torch.get_rng_state()}
        tmp = self.out / "checkpoint.pt.tmp"
        torch.save(state, tmp)
        tmp.replace(self.out / "checkpoint.pt")

    def _resume(self):
        self._pending_optimizer = None
        path = self.out / "checkpoint.pt"
        if not path.is_file():
            return
        state = torch.load(path, map_location="cpu", weights_only=False)
        if state["detector"]["classes"] != self.classes:
            raise ValueError(f"{path}: a checkpoint of another class list; use another --work folder")
        defaults = TrainConfig()
        saved = {k: state["train"].get(k, getattr(defaults, k)) for k in RESUME_MUST_MATCH}
        changed = [k for k in RESUME_MUST_MATCH if saved[k] != getattr(self.cfg, k)]
        if changed:
            raise ValueError(f"{path}: the checkpoint was trained with other settings ("
                             + ", ".join(f"{k} {saved[k]!r} != {getattr(self.cfg, k)!r}" for k in changed)
                             + "); use the same options to resume, or another --work folder")
        for k, m in self.models.items():
            m.load_state_dict(state["models"][k])
        self.stage, self.epoch = state["stage"], state["epoch"]
        self.history, self.evals = state["history"], state["evals"]
        self.elapsed_s = state.get("elapsed_s", 0.0)
        self.iteration, self.epoch_rng = state.get("iteration", 0), state.get("epoch_rng")
        self.rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
        if self.stage < len(self.stages()) and (self.epoch > 0 or self.iteration > 0):
            self._pending_optimizer = state["optimizer"]
        if self.stage >= len(self.stages()):
            _log(self.out, f"resumed from {path}: training already finished")
        else:
            _log(self.out, f"resumed from {path}: stage {self.stage + 1} of {len(self.stages())}, "
                           f"{self.epoch} epochs of it done" + (f" and {self.iteration} batches" if self.iteration else ""))

    def write_curves(self):
        with open(self.out / "history.csv", "w", newline="") as fh:
            keys = sorted({k for r in self.history for k in r}, key=lambda k: (k not in ("stage", "epoch", "iteration"), k))
            w = csv.DictWriter(fh, fieldnames=keys)
            w.writeheader()
            w.writerows(self.history)
        (self.out / "evals.json").write_text(json.dumps(self.evals, indent=1))
        plot_curves(self.history, self.evals, self.out / "curves.png")


def plot_curves(history, evals, path: Path) -> None:
    """Training loss terms (moving average of 25 iterations) and the held-out mAP."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4))
    keys = [k for k in ("rpn_objectness", "rpn_box", "roi_class", "roi_box") if any(k in r for r in history)]
    for k in keys:
        xs = [i for i, r in enumerate(history) if k in r]
        ys = np.array([history[i][k] for i in xs])
        if len(ys) >= 25:
            ys = np.convolve(ys, np.ones(25) / 25, mode="same")
        ax.plot(xs, ys, label=k, lw=1)
    stages = [(i, r["stage"]) for i, r in enumerate(history) if i == 0 or history[i - 1]["stage"] != r["stage"]]
    for i, s in stages:
        ax.axvline(i, color="grey", lw=0.5)
        ax.text(i, ax.get_ylim()[1] if keys else 1, s, fontsize=7, va="top")
    ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel("loss")
    ax.legend(fontsize=8)
    if evals:
        it = [e["iteration"] for e in evals]
        bx.plot(it, [e["map50"] for e in evals], "o-", label="mAP @0.5")
        bx.plot(it, [e["map70"] for e in evals], "s-", label="mAP @0.7")
        bx.set_ylim(0, 1)
        bx.legend()
    bx.set_xlabel("iteration")
    bx.set_title("held-out mAP (monitoring)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
