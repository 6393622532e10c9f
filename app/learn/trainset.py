"""Training data in tensors: the split by trajectory segment and the cached network-side arrays."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from app.errors import DatasetError
from app.learn.preprocess import (
    Normalisation,
    compute_normalisation,
    normalise_inplace,
    resize_images,
    translation_to_target,
)
from app.learn.rotations import encode_rotation, yaw_of_quats, yaw_order

if TYPE_CHECKING:
    from app.dataset.reader import TrainingData

log = logging.getLogger(__name__)


def split_by_segment(segment: np.ndarray, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(train indices, validation indices): whole trajectory segments go to one side.

    Neighbouring frames of one segment look almost alike; splitting frames at random would leak them
    into validation and flatter the model.
    """
    segment = np.asarray(segment)
    ids = np.unique(segment)
    if len(ids) < 2:
        raise DatasetError(
            f"the dataset has {len(ids)} trajectory segment(s); a validation split needs at least 2 "
            f"(collect more segments, or join several runs with --dataset DIR DIR ...)"
        )
    order = np.random.default_rng(seed).permutation(ids)
    counts = {int(s): int(c) for s, c in zip(*np.unique(segment, return_counts=True), strict=True)}
    target = val_fraction * len(segment)
    val_ids: list[int] = []
    total = 0
    for s in order[:-1]:  # keep at least one segment for training
        if total >= target:
            break
        val_ids.append(int(s))
        total += counts[int(s)]
    is_val = np.isin(segment, val_ids)
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


@dataclass
class PreparedData:
    """Resized images and targets on the training device; validation images already normalised."""

    norm: Normalisation
    train_images: torch.Tensor  # (N, 3, S, S) in [0, 1]: augmented, then normalised per batch
    train_t: torch.Tensor  # (N, 3) normalised translation
    train_rot: torch.Tensor  # (N, k) rotation targets
    val_images: torch.Tensor  # (M, 3, S, S) normalised
    val_t: torch.Tensor
    val_rot: torch.Tensor
    val_t_m: np.ndarray  # (M, 3) metres, for the metrics
    val_q: np.ndarray  # (M, 4)
    train_idx: np.ndarray
    val_idx: np.ndarray

    def info(self) -> dict[str, Any]:
        return {"train_samples": len(self.train_idx), "val_samples": len(self.val_idx)}


def prepare(
    data: TrainingData,
    input_size_px: int,
    rotation: str,
    val_fraction: float,
    seed: int,
    device: str,
    tool_mask: tuple[float, ...] = (),
    input_norm: str = "dataset",
) -> PreparedData:
    """Split ``data`` (app.dataset TrainingData), resize once, compute statistics on the train side.

    The training images stay resized [0, 1]: each batch is augmented (``app.learn.augment``), then
    normalised; the validation images are normalised here once, never augmented."""
    if len(data.images) == 0:
        raise DatasetError(f"no samples in {', '.join(data.source_dirs)}; collect data first")
    train_idx, val_idx = split_by_segment(data.segment, val_fraction, seed)
    _warn_if_tilted(data.q_wxyz, rotation)
    resized = resize_images(data.images, input_size_px)
    height, width = data.images.shape[1:3]
    tr = torch.from_numpy(train_idx)
    va = torch.from_numpy(val_idx)
    norm = compute_normalisation(resized[tr], data.t_xyz_m[train_idx], (width, height), tool_mask, input_norm)

    def targets(idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        t = torch.from_numpy(translation_to_target(data.t_xyz_m[idx], norm)).float()
        rot = torch.from_numpy(encode_rotation(data.q_wxyz[idx], rotation)).float()
        return t.to(device), rot.to(device)

    train_t, train_rot = targets(train_idx)
    val_t, val_rot = targets(val_idx)
    return PreparedData(
        norm=norm,
        train_images=resized[tr].to(device),
        train_t=train_t,
        train_rot=train_rot,
        val_images=normalise_inplace(resized[va], norm).to(device),
        val_t=val_t,
        val_rot=val_rot,
        val_t_m=np.asarray(data.t_xyz_m[val_idx], dtype=np.float64),
        val_q=np.asarray(data.q_wxyz[val_idx], dtype=np.float64),
        train_idx=train_idx,
        val_idx=val_idx,
    )


def _warn_if_tilted(q_wxyz: np.ndarray, rotation: str) -> None:
    if not yaw_order(rotation):
        return
    q = np.asarray(q_wxyz)
    tilt = 2.0 * np.arcsin(np.clip(np.linalg.norm(q[:, 1:3], axis=1), 0.0, 1.0))
    if float(np.max(tilt, initial=0.0)) > 0.02:
        log.warning(
            "the yaw head ignores tilt, but labels tilt up to %.3f rad (yaw range %.2f rad); "
            "use rot6d or quat for this data",
            float(tilt.max()),
            float(np.ptp(yaw_of_quats(q))),
        )
