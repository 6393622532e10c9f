"""Inference: camera frame -> pose correction, through the same preprocessing as training."""

from __future__ import annotations

import logging
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from app.learn.preprocess import frame_to_input, images_to_input, outputs_to_pose
from app.learn.rotations import symmetry_rad
from app.learn.store import LoadedModel

log = logging.getLogger(__name__)
_BATCH = 256


@dataclass(frozen=True)
class Correction:
    """The predicted correction from the current tool pose to P0, in the current tool frame."""

    t_xyz_m: np.ndarray  # (3,)
    q_wxyz: np.ndarray  # (4,) unit, w >= 0
    latency_s: float  # frame in -> correction out, this process's wall clock


class PoseCorrector:
    """Batch-of-one predictor for the control loop (CPU, eval mode, no autograd).

    With ``optimise`` the network is traced and passed through ``torch.jit.optimize_for_inference``
    (conv + ReLU fusion, oneDNN kernels): about 40 % less latency on this CPU, outputs equal to the
    eager network to ~1e-8. It falls back to the eager network if tracing fails.
    """

    def __init__(self, loaded: LoadedModel, warmup: int = 3, optimise: bool = True):
        self.model = loaded
        self.net = loaded.net.to("cpu").eval()
        self.norm = loaded.norm
        self.rotation = loaded.spec.rotation
        # the turn after which the predicted yaw repeats (the object's symmetry for a yaw/k head)
        self.yaw_period_rad = symmetry_rad(self.rotation)
        self._forward = _optimised(self.net, self.norm.input_size_px) if optimise else self.net
        width, height = self.norm.storage_size_px
        blank = np.zeros((height, width, 3), dtype=np.uint8)
        for _ in range(warmup):  # the first passes allocate and pick kernels: keep them out of the loop
            self.predict(blank)

    def predict(self, frame_rgb: np.ndarray) -> Correction:
        start = time.perf_counter()
        with torch.inference_mode():
            t_norm, rot = self._forward(frame_to_input(frame_rgb, self.norm))
        t_m, q = outputs_to_pose(t_norm, rot, self.rotation, self.norm)
        return Correction(t_xyz_m=t_m[0], q_wxyz=q[0], latency_s=time.perf_counter() - start)


def _optimised(net: torch.nn.Module, input_size_px: int) -> Callable:
    example = torch.zeros(1, 3, input_size_px, input_size_px)
    try:
        # torch marks TorchScript deprecated (torch.compile needs a C++ toolchain at run time); it still
        # works, and should it go, AttributeError lands us on the eager network below
        with warnings.catch_warnings(), torch.inference_mode():
            warnings.simplefilter("ignore", DeprecationWarning)
            return torch.jit.optimize_for_inference(torch.jit.trace(net, example))
    except (RuntimeError, AttributeError) as exc:  # eager is correct, only slower
        log.warning("could not optimise the network for inference (%s); using it as it is", exc)
        return net


def predict_stored(loaded: LoadedModel, images_rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Batched predictions for stored (storage-size) images: (t_xyz_m (N, 3), q_wxyz (N, 4))."""
    net = loaded.net.eval()
    device = next(net.parameters()).device
    t_parts, q_parts = [], []
    with torch.inference_mode():
        for start in range(0, len(images_rgb), _BATCH):
            x = images_to_input(images_rgb[start : start + _BATCH], loaded.norm).to(device)
            t_norm, rot = net(x)
            t_m, q = outputs_to_pose(t_norm, rot, loaded.spec.rotation, loaded.norm)
            t_parts.append(t_m)
            q_parts.append(q)
    if not t_parts:
        return np.zeros((0, 3)), np.zeros((0, 4))
    return np.concatenate(t_parts), np.concatenate(q_parts)
