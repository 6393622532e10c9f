"""Train the pose-correction network on one or more datasets and write it to the model store.

Loss (per sample) = MSE(translation, metres) + w * MSE(rotation head), w = 0.01 (Johns 2021) by default
(``[train] rotation_loss_weight``), q and -q scored alike. The network learns translation in normalised
units, so the optimiser sees that loss divided by the label variance: the same minimum, better
conditioned; logs and curves show the loss in the paper's units. Adam at 1e-4, halved when validation
stalls, early stopping, validation split by trajectory segment; optionally the weights' moving average
is scored and saved instead (``[train] ema_decay``, app/learn/averaging.py). A seed gives a
reproducible CPU run: fixed threads, deterministic algorithms, and every epoch reseeds its shuffling,
dropout and augmentation from (seed, epoch), so a resumed run is the same run.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from app.errors import ConfigError
from app.learn.augment import Augmentation
from app.learn.averaging import WeightAverage
from app.learn.loss import pose_loss
from app.learn.model import ArchSpec, build_model, init_output_bias, parse_arch
from app.learn.preprocess import normalise_inplace
from app.learn.trainset import prepare
from app.learn.trainstate import Run, TrainResult, evaluate_prepared, load_resume_state, save_state

if TYPE_CHECKING:
    from app.config.schema import TrainConfig
    from app.dataset.reader import TrainingData

log = logging.getLogger(__name__)


@dataclass
class EpochStats:
    """What one epoch did; passed to the progress callback (the TUI draws live curves from it)."""

    epoch: int
    epochs: int
    train_loss: float
    val_loss: float
    val_translation_error_m: float  # mean
    val_rotation_error_rad: float  # mean
    val_accuracy: float
    lr: float
    epoch_time_s: float
    best_val_loss: float
    improved: bool

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def resolve_device(name: str) -> str:
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("train.device = 'cuda' but torch sees no CUDA device; use 'auto' or 'cpu'")
    return name


def cpu_threads(requested: int) -> int:
    return requested if requested > 0 else max(1, min(8, os.cpu_count() or 1))


@contextmanager
def deterministic_torch(threads: int) -> Iterator[None]:
    """Fixed thread count and deterministic kernels for the run; the process settings come back after."""
    old_threads = torch.get_num_threads()
    old_det = torch.are_deterministic_algorithms_enabled()
    old_warn = torch.is_deterministic_algorithms_warn_only_enabled()
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")  # cuBLAS determinism (CUDA only)
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True, warn_only=True)
    old_benchmark = torch.backends.cudnn.benchmark
    torch.backends.cudnn.benchmark = False
    try:
        yield
    finally:
        torch.set_num_threads(old_threads)
        torch.use_deterministic_algorithms(old_det, warn_only=old_warn)
        torch.backends.cudnn.benchmark = old_benchmark


def train_from_dirs(
    dataset_dirs: Sequence[str | os.PathLike], cfg: TrainConfig, model_dir: str | os.PathLike, **kwargs: Any
) -> TrainResult:
    """Load the datasets with ``app.dataset.load_for_training`` and train (see :func:`train_model`)."""
    from app.dataset import load_for_training

    return train_model(load_for_training([str(d) for d in dataset_dirs]), cfg, model_dir, **kwargs)


def arch_of(cfg: TrainConfig) -> ArchSpec:
    """The network a ``[train]`` section describes (raises ConfigError on a bad arch string)."""
    return parse_arch(cfg.arch, cfg.input_size_px, cfg.dropout, cfg.fc_widths, cfg.yaw_symmetry_deg)


def train_model(
    data: TrainingData,
    cfg: TrainConfig,
    model_dir: str | os.PathLike,
    *,
    callback: Callable[[EpochStats], None] | None = None,
    stop_requested: Callable[[], bool] | None = None,
    resume: bool = False,
    metadata: dict[str, Any] | None = None,
) -> TrainResult:
    """Train on ``data`` (an ``app.dataset.TrainingData``) and save the best epoch to ``model_dir``.

    Writes ``model.safetensors`` + ``model.json`` + ``loss_curve.png`` there, and a checkpoint after
    every epoch (removed when the run completes; ``resume=True`` continues from it). ``callback``
    gets each epoch's :class:`EpochStats`; ``stop_requested`` is polled between batches (a stop
    keeps the checkpoint and still saves the best epoch so far).
    """
    device = resolve_device(cfg.device)
    spec = arch_of(cfg)
    threads = cpu_threads(cfg.cpu_threads)
    with deterministic_torch(threads):
        torch.manual_seed(cfg.seed)
        prep = prepare(
            data, spec.input_size_px, spec.rotation, cfg.val_fraction, cfg.seed, device, cfg.tool_mask,
            cfg.input_norm,
        )  # fmt: skip
        net = build_model(spec).to(device)
        init_output_bias(net, prep.train_rot.mean(dim=0))
        optimizer = torch.optim.Adam(net.parameters(), lr=cfg.lr)
        average = WeightAverage(net, cfg.ema_decay) if cfg.ema_decay > 0 else None
        run = Run(cfg, spec, prep, data, net, optimizer, Path(model_dir), device, threads, average)
        load_resume_state(run, resume)
        log.info(
            "training %s at %d px on %s, torch threads %d: %d train / %d validation samples, epochs %d..%d",
            *(spec.name, spec.input_size_px, device, threads, len(prep.train_idx), len(prep.val_idx)),
            *(run.progress.epoch + 1, cfg.epochs),
        )
        reason = _run_epochs(run, callback, stop_requested)
        return save_state(run, reason, metadata or {})


def _run_epochs(
    run: Run, callback: Callable[[EpochStats], None] | None, stop_requested: Callable[[], bool] | None
) -> str:
    """Epochs until early stop, the epoch cap or a stop request; returns which."""
    progress = run.progress
    for epoch in range(progress.epoch + 1, run.cfg.epochs + 1):
        start = time.perf_counter()
        train_loss = _train_epoch(run, epoch, stop_requested)
        if train_loss is None:
            return "cancelled"
        val_loss, metrics = evaluate_prepared(run)
        improved = progress.record(val_loss * run.loss_scale_m2, run, epoch)
        stats = EpochStats(
            epoch=epoch,
            epochs=run.cfg.epochs,
            train_loss=train_loss * run.loss_scale_m2,
            val_loss=val_loss * run.loss_scale_m2,
            val_translation_error_m=metrics["translation_error_m"]["mean"],
            val_rotation_error_rad=metrics["rotation_error_rad"]["mean"],
            val_accuracy=metrics["accuracy"],
            lr=run.optimizer.param_groups[0]["lr"],
            epoch_time_s=time.perf_counter() - start,
            best_val_loss=progress.best_val_loss,
            improved=improved,
        )
        progress.history.append(stats.to_dict())
        progress.checkpoint(run)
        _log_epoch(stats)
        if callback is not None:
            callback(stats)
        if progress.since_best >= run.cfg.early_stop_patience_epochs:
            log.info("early stop: no improvement for %d epochs", progress.since_best)
            return "early_stop"
        if stop_requested is not None and stop_requested():
            return "cancelled"
    return "max_epochs"


def _train_epoch(run: Run, epoch: int, stop_requested: Callable[[], bool] | None) -> float | None:
    """One pass over the training split; mean normalised loss, or None when a stop was requested."""
    cfg, prep, net = run.cfg, run.prep, run.net
    augment = Augmentation.from_config(cfg)  # training only: validation, evaluation, inference never
    epoch_seed = cfg.seed * 1_000_003 + epoch
    generator = torch.Generator().manual_seed(epoch_seed)
    torch.manual_seed(epoch_seed + 1)  # dropout draws
    net.train()
    n = len(prep.train_idx)
    order = torch.randperm(n, generator=generator).to(prep.train_images.device)
    total = 0.0
    first_step = (epoch - 1) * math.ceil(n / cfg.batch_size)
    for step, start in enumerate(range(0, n, cfg.batch_size), start=first_step):
        if stop_requested is not None and stop_requested():
            return None
        idx = order[start : start + cfg.batch_size]
        images = augment(prep.train_images[idx], generator)
        images = normalise_inplace(images, prep.norm)  # the indexed batch is a copy: in place is safe
        t_pred, rot_pred = net(images)
        loss = pose_loss(
            t_pred, rot_pred, prep.train_t[idx], prep.train_rot[idx], run.spec.rotation, run.rot_weight
        )
        run.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        run.optimizer.step()
        if run.average is not None:
            run.average.update(step)
        total += float(loss.detach()) * len(idx)
    mean = total / max(n, 1)
    if not math.isfinite(mean):
        raise ConfigError(f"training diverged at epoch {epoch} (loss {mean}); lower train.lr (now {cfg.lr})")
    return mean


def _log_epoch(s: EpochStats) -> None:
    log.info(
        "epoch %d/%d train %.3e val %.3e%s | val t %.2f mm r %.4f rad acc %.2f | lr %.1e | %.2f s",
        *(s.epoch, s.epochs, s.train_loss, s.val_loss, " *" if s.improved else ""),
        *(s.val_translation_error_m * 1000, s.val_rotation_error_rad, s.val_accuracy, s.lr, s.epoch_time_s),
    )
