"""Resumable training checkpoints: one safetensors file, written atomically after every epoch.

It holds the current weights (``model.*``), the best weights so far (``best.*``), the weight average
when ``[train] ema_decay`` keeps one (``average.*``), Adam's moments
(``opt.<i>.*``) and, in the file's metadata, a JSON state (epoch, history, lr, plateau counters, the
settings and dataset hash it belongs to). One file means a kill leaves either the previous epoch's
checkpoint or this one, never a mix; no pickle is involved.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save as save_safetensors_bytes

from app.dataset.format import write_file_atomic
from app.errors import ModelError

CHECKPOINT_FILE = "checkpoint.safetensors"


def save_checkpoint(
    folder: Path,
    net: torch.nn.Module,
    best_state: dict[str, torch.Tensor],
    optimizer: torch.optim.Optimizer,
    state: dict[str, Any],
    average: torch.nn.Module | None = None,
) -> Path:
    tensors: dict[str, torch.Tensor] = {}
    groups = {"model": net.state_dict(), "best": best_state}
    if average is not None:
        groups["average"] = average.state_dict()
    for group, values in groups.items():
        for key, value in values.items():
            tensors[f"{group}.{key}"] = value.detach().cpu().contiguous()
    for index, slots in optimizer.state_dict()["state"].items():
        for name, value in slots.items():
            tensors[f"opt.{index}.{name}"] = torch.as_tensor(value).detach().cpu().contiguous()
    data = save_safetensors_bytes(tensors, metadata={"state": json.dumps(state)})
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / CHECKPOINT_FILE
    write_file_atomic(path, data, durable=True)
    return path


def load_checkpoint(path: Path) -> tuple[dict[str, Any], dict[str, dict[str, torch.Tensor]]]:
    """(JSON state, {"model": ..., "best": ..., "average": ..., "opt": {"<i>.<name>": tensor}})."""
    try:
        with safe_open(str(path), framework="pt") as f:
            state = json.loads((f.metadata() or {})["state"])
            groups: dict[str, dict[str, torch.Tensor]] = {"model": {}, "best": {}, "average": {}, "opt": {}}
            for key in f.keys():  # noqa: SIM118 - safe_open is not a mapping
                prefix, rest = key.split(".", 1)
                groups[prefix][rest] = f.get_tensor(key)
    except (SafetensorError, OSError, KeyError, ValueError) as exc:
        raise ModelError(
            f"checkpoint {path} is unreadable ({exc}); delete it to start the training afresh"
        ) from exc
    return state, groups


def restore_optimizer(optimizer: torch.optim.Optimizer, slots: dict[str, torch.Tensor], lr: float) -> None:
    sd = optimizer.state_dict()
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, value in slots.items():
        index, name = key.split(".", 1)
        state.setdefault(int(index), {})[name] = value
    sd["state"] = state
    for group in sd["param_groups"]:
        group["lr"] = lr
    optimizer.load_state_dict(sd)
