"""Training bookkeeping: plateau / early-stop counters, checkpoint resume, validation, the final save."""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from app.dataset.check import label_ranges
from app.errors import ModelError
from app.learn.averaging import WeightAverage
from app.learn.calibration import calibrated, fit_output_calibration
from app.learn.checkpoint import CHECKPOINT_FILE, load_checkpoint, restore_optimizer, save_checkpoint
from app.learn.curves import plot_loss_curve
from app.learn.loss import pose_loss
from app.learn.metrics import pose_metrics
from app.learn.model import ArchSpec, PoseNet
from app.learn.preprocess import outputs_to_pose
from app.learn.store import CURVE_FILE, round_to_stored_dtype, save_model
from app.learn.trainset import PreparedData

if TYPE_CHECKING:
    from app.config.schema import TrainConfig
    from app.dataset.reader import TrainingData

log = logging.getLogger(__name__)

# settings that may change between a checkpoint and its resumption without changing the experiment
RESUMABLE_CHANGES = ("epochs", "device", "cpu_threads", "early_stop_patience_epochs")
_EVAL_CHUNK = 512


@dataclass
class Progress:
    epoch: int = 0  # last completed epoch
    history: list[dict[str, Any]] = field(default_factory=list)
    best_val_loss: float = math.inf  # paper units
    best_epoch: int = 0
    plateau_ref: float = math.inf  # last val loss that counted as an improvement (min_delta)
    bad_epochs: int = 0  # towards the next lr cut
    since_best: int = 0  # towards early stopping
    best_state: dict[str, torch.Tensor] = field(default_factory=dict)

    def record(self, val_loss: float, run: Run, epoch: int) -> bool:
        """Update the counters with this epoch's validation loss; True when it is the best so far."""
        cfg = run.cfg
        self.epoch = epoch
        improved = val_loss < self.best_val_loss
        if improved:
            self.best_val_loss, self.best_epoch = val_loss, epoch
            self.best_state = {k: v.detach().clone() for k, v in run.scored_net.state_dict().items()}
        if val_loss < self.plateau_ref * (1.0 - cfg.min_delta):
            self.plateau_ref, self.bad_epochs, self.since_best = val_loss, 0, 0
            return improved
        self.bad_epochs += 1
        self.since_best += 1
        if self.bad_epochs >= cfg.lr_patience_epochs:
            for group in run.optimizer.param_groups:
                group["lr"] *= cfg.lr_decay_factor
            self.bad_epochs = 0
            log.info("validation plateau: lr -> %.2e", run.optimizer.param_groups[0]["lr"])
        return improved

    def checkpoint(self, run: Run) -> None:
        state = {
            "epoch": self.epoch,
            "history": self.history,
            "best_val_loss": self.best_val_loss,
            "best_epoch": self.best_epoch,
            "plateau_ref": self.plateau_ref,
            "bad_epochs": self.bad_epochs,
            "since_best": self.since_best,
            "lr": run.optimizer.param_groups[0]["lr"],
            "config": dataclasses.asdict(run.cfg),
            "content_hash": run.data.content_hash,
            "arch": run.spec.to_dict(),
            "normalisation": run.prep.norm.to_dict(),
        }
        average = run.average.net if run.average is not None else None
        save_checkpoint(run.folder, run.net, self.best_state, run.optimizer, state, average)


@dataclass
class TrainResult:
    """What a finished (or stopped) run produced; built by :func:`save_state`."""

    model_dir: Path
    spec: ArchSpec
    best_epoch: int
    best_val_loss: float
    epochs_run: int
    stopped_reason: str  # "early_stop", "max_epochs", "cancelled"
    device: str
    history: list[dict[str, Any]] = field(default_factory=list)
    val_metrics: dict[str, Any] = field(default_factory=dict)
    samples: dict[str, int] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        times = [h["epoch_time_s"] for h in self.history]
        return {
            "model_dir": str(self.model_dir),
            "arch": self.spec.name,
            "input_size_px": self.spec.input_size_px,
            "best_epoch": self.best_epoch,
            "best_val_loss": self.best_val_loss,
            "epochs_run": self.epochs_run,
            "stopped_reason": self.stopped_reason,
            "device": self.device,
            "mean_epoch_time_s": float(np.mean(times)) if times else float("nan"),
            "samples": self.samples,
            "val_metrics": self.val_metrics,
        }


@dataclass
class Run:
    """Everything one training run works on."""

    cfg: TrainConfig
    spec: ArchSpec
    prep: PreparedData
    data: TrainingData
    net: PoseNet
    optimizer: torch.optim.Optimizer
    folder: Path
    device: str
    threads: int
    average: WeightAverage | None = None  # [train] ema_decay > 0: scored and saved instead of net
    progress: Progress = field(default_factory=Progress)

    @property
    def scored_net(self) -> PoseNet:
        """The network that validation scores and the store receives."""
        return self.average.net if self.average is not None else self.net  # type: ignore[return-value]

    @property
    def loss_scale_m2(self) -> float:
        """Normalised translation MSE x this = MSE in m^2 (the paper's units)."""
        return self.prep.norm.t_scale_m**2

    @property
    def rot_weight(self) -> float:
        """The paper's rotation weight in the normalised loss (same minimum, better conditioned)."""
        return self.cfg.rotation_loss_weight / self.loss_scale_m2


def load_resume_state(run: Run, resume: bool) -> None:
    """Without ``resume``, refuse to overwrite an unfinished run; with it, continue from its checkpoint."""
    path = run.folder / CHECKPOINT_FILE
    if not path.is_file():
        if resume:
            log.info("no checkpoint in %s: starting afresh", run.folder)
        return
    if not resume:
        raise ModelError(
            f"{path} holds an unfinished training run; pass --resume to continue it, or delete the "
            f"file (or choose another --out) to start afresh"
        )
    state, groups = load_checkpoint(path)
    _check_same_run(path, state, run.cfg, run.data.content_hash)
    run.net.load_state_dict(groups["model"])
    if run.average is not None:
        run.average.net.load_state_dict(groups["average"])
    restore_optimizer(run.optimizer, {k: v.to(run.device) for k, v in groups["opt"].items()}, state["lr"])
    log.info("resuming %s from epoch %d (best %d)", run.spec.name, state["epoch"], state["best_epoch"])
    run.progress = Progress(
        epoch=int(state["epoch"]),
        history=list(state["history"]),
        best_val_loss=float(state["best_val_loss"]),
        best_epoch=int(state["best_epoch"]),
        plateau_ref=float(state["plateau_ref"]),
        bad_epochs=int(state["bad_epochs"]),
        since_best=int(state["since_best"]),
        best_state={k: v.to(run.device) for k, v in groups["best"].items()},
    )


def _check_same_run(path: Path, state: dict[str, Any], cfg: TrainConfig, content_hash: str) -> None:
    if state.get("content_hash") != content_hash:
        raise ModelError(
            f"{path} was trained on other data (content hash {str(state.get('content_hash'))[:12]}..., "
            f"now {content_hash[:12]}...); resume with the same --dataset folders or start afresh"
        )

    def as_stored(c: TrainConfig) -> dict[str, Any]:
        return json.loads(json.dumps(dataclasses.asdict(c)))  # tuples become lists, as in the checkpoint

    # a checkpoint made before a setting existed ran with that setting's default
    old, new = {**as_stored(type(cfg)()), **state.get("config", {})}, as_stored(cfg)
    changed = [k for k in new if k not in RESUMABLE_CHANGES and old.get(k) != new[k]]
    if changed:
        k = changed[0]
        raise ModelError(
            f"{path} was made with {k}={old.get(k)!r}, now {k}={new[k]!r}; resume with the same "
            f"settings (only {', '.join(RESUMABLE_CHANGES)} may change) or start afresh"
        )


def evaluate_prepared(run: Run, net: PoseNet | None = None) -> tuple[float, dict[str, Any]]:
    """Validation loss (normalised units) and the paper's metrics on the validation split of ``net``
    (default: the scored net, the weight average when there is one)."""
    loss, t_m, q = _predict_validation(run, net if net is not None else run.scored_net)
    return loss, pose_metrics(t_m, q, run.prep.val_t_m, run.prep.val_q, run.spec.rotation)


def _predict_validation(run: Run, net: PoseNet) -> tuple[float, np.ndarray, np.ndarray]:
    prep = run.prep
    net.eval()
    t_out, r_out = [], []
    with torch.inference_mode():
        for start in range(0, len(prep.val_idx), _EVAL_CHUNK):
            t_pred, rot_pred = net(prep.val_images[start : start + _EVAL_CHUNK])
            t_out.append(t_pred)
            r_out.append(rot_pred)
        t_pred, rot_pred = torch.cat(t_out), torch.cat(r_out)
        loss = pose_loss(t_pred, rot_pred, prep.val_t, prep.val_rot, run.spec.rotation, run.rot_weight)
    t_m, q = outputs_to_pose(t_pred, rot_pred, run.spec.rotation, prep.norm)
    return float(loss), t_m, q


def _calibrate(run: Run) -> dict[str, Any]:
    """Fit the output calibration on the validation split (app/learn/calibration.py); it becomes part of
    the normalisation the model is saved with. Returns the validation metrics before it."""
    prep = run.prep
    _, t_m, q = _predict_validation(run, run.net)
    before = pose_metrics(t_m, q, prep.val_t_m, prep.val_q, run.spec.rotation)
    cal = fit_output_calibration(t_m, q, prep.val_t_m, prep.val_q, run.spec.rotation)
    run.prep = dataclasses.replace(prep, norm=calibrated(prep.norm, cal))
    log.info(
        "output calibration: t gain %s, offset %s m, yaw gain %.4f", cal.t_gain, cal.t_offset_m, cal.yaw_gain
    )
    return {"fit": cal.to_dict(), "fitted_on": "validation split", "validation_before": before}


def save_state(run: Run, reason: str, metadata: dict[str, Any]) -> TrainResult:
    """Write the best epoch to the store (model, metadata, curve); drop the checkpoint if complete."""
    progress = run.progress
    if not progress.best_state:
        raise ModelError(f"training stopped ({reason}) before its first epoch completed: no model written")
    run.net.load_state_dict(progress.best_state)
    round_to_stored_dtype(run.net, run.cfg.weights_dtype)
    calibration = _calibrate(run) if run.cfg.calibrate_outputs else None
    _, val_metrics = evaluate_prepared(run, run.net)
    meta = _model_metadata(run, reason, val_metrics, metadata)
    if calibration is not None:
        meta["calibration"] = calibration
    save_model(run.folder, run.net.to("cpu").eval(), run.prep.norm, meta, run.cfg.weights_dtype)
    title = f"{meta['object']}/{meta['family']} {run.spec.name}"
    plot_loss_curve(progress.history, run.folder / CURVE_FILE, title=title)
    if reason != "cancelled":
        (run.folder / CHECKPOINT_FILE).unlink(missing_ok=True)
    return TrainResult(
        model_dir=run.folder,
        spec=run.spec,
        best_epoch=progress.best_epoch,
        best_val_loss=progress.best_val_loss,
        epochs_run=progress.epoch,
        stopped_reason=reason,
        device=run.device,
        history=progress.history,
        val_metrics=val_metrics,
        samples={"total": len(run.data.images), **run.prep.info()},
    )


def _model_metadata(
    run: Run, reason: str, val_metrics: dict[str, Any], extra: dict[str, Any]
) -> dict[str, Any]:
    data, progress = run.data, run.progress
    times = [h["epoch_time_s"] for h in progress.history]
    return {
        "object": extra.get("object", common_meta(data.metas, "object")),
        "family": extra.get("family", common_meta(data.metas, "family")),
        "datasets": {
            "paths": list(data.source_dirs),
            "content_hash": data.content_hash,
            "samples": len(data.images),
            **run.prep.info(),
            "val_segments": len(np.unique(data.segment[run.prep.val_idx])),
            # The controller refuses predictions outside what the model was trained on.
            "label_ranges": label_ranges({"t_xyz_m": data.t_xyz_m, "q_wxyz": data.q_wxyz}),
        },
        "training": {
            "config": dataclasses.asdict(run.cfg),
            "device": run.device,
            "cpu_threads": run.threads,
            "epochs_run": progress.epoch,
            "best_epoch": progress.best_epoch,
            "best_val_loss": progress.best_val_loss,
            "stopped_reason": reason,
            "mean_epoch_time_s": float(np.mean(times)) if times else None,
            "history": progress.history,
        },
        "eval": {"validation": val_metrics},
        **{k: v for k, v in extra.items() if k not in ("object", "family")},
    }


def common_meta(metas: list[dict[str, Any]], key: str) -> str | None:
    """The value the datasets' metadata share for ``key`` (object, family), or None if they differ."""
    values = {m.get(key) for m in metas}
    return values.pop() if len(values) == 1 else None
