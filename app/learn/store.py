"""The model store: ``models/<object>/<family>/`` holds ``model.safetensors`` + ``model.json``.

Weights are safetensors only (tensors, no code): a pickle (``torch.save``'s .pt zip, a .pkl) is
recognised by its first bytes and refused without being unpickled. The JSON records the architecture,
input size, normalisation, datasets (paths + content hash), training settings, evaluation, date,
software version and the sha256 of the weights file, which loading checks.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import logging
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load as load_safetensors_bytes
from safetensors.torch import save as save_safetensors_bytes

import app
from app.dataset.format import write_file_atomic
from app.errors import ModelError
from app.learn.calibration import calibration_problem
from app.learn.model import ArchSpec, PoseNet, build_model
from app.learn.preprocess import Normalisation

log = logging.getLogger(__name__)

WEIGHTS_FILE = "model.safetensors"
META_FILE = "model.json"
CURVE_FILE = "loss_curve.png"
MODEL_FORMAT = "c2f-pose-model"
MODEL_FORMAT_VERSION = 1
PICKLE_SUFFIXES = (".pt", ".pth", ".pkl", ".pickle", ".bin", ".ckpt")


@dataclass
class LoadedModel:
    """A verified model, ready for inference (eval mode)."""

    net: PoseNet
    spec: ArchSpec
    norm: Normalisation
    metadata: dict[str, Any]
    model_dir: Path

    @property
    def input_size_px(self) -> int:
        return self.spec.input_size_px


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


WEIGHTS_DTYPES = {"float32": torch.float32, "float16": torch.float16}


def state_to_bytes(net: torch.nn.Module, weights_dtype: str = "float32") -> bytes:
    """The state dict as safetensors; floating tensors stored as ``weights_dtype`` (loading casts back)."""
    dtype = WEIGHTS_DTYPES[weights_dtype]
    state = {
        k: (v.to(dtype) if v.is_floating_point() else v).detach().to("cpu").contiguous()
        for k, v in net.state_dict().items()
    }
    bad = [k for k, v in state.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if bad:
        fix = 'set [train] weights_dtype = "float32", or ' if weights_dtype != "float32" else ""
        raise ModelError(
            f"weights {', '.join(bad[:3])} are not finite as {weights_dtype} (too large for it, or the run "
            f"diverged): {fix}lower [train] lr and retrain"
        )
    return save_safetensors_bytes(state)


def round_to_stored_dtype(net: torch.nn.Module, weights_dtype: str) -> None:
    """Round the float weights in place to what ``weights_dtype`` keeps, so the net in memory predicts
    exactly what the stored model will (its recorded metrics are the stored model's)."""
    dtype = WEIGHTS_DTYPES[weights_dtype]
    with torch.no_grad():
        for v in net.state_dict().values():
            if v.is_floating_point():
                v.copy_(v.to(dtype).to(v.dtype))


def save_model(
    model_dir: str | os.PathLike,
    net: PoseNet,
    norm: Normalisation,
    metadata: dict[str, Any],
    weights_dtype: str = "float32",
) -> Path:
    """Write weights then metadata (each atomically); returns the model folder."""
    folder = Path(model_dir)
    folder.mkdir(parents=True, exist_ok=True)
    data = state_to_bytes(net, weights_dtype)
    write_file_atomic(folder / WEIGHTS_FILE, data)
    meta = {
        "format": MODEL_FORMAT,
        "format_version": MODEL_FORMAT_VERSION,
        **metadata,
        "arch": net.spec.to_dict(),
        "input_size_px": net.spec.input_size_px,
        "normalisation": norm.to_dict(),
        "weights_file": WEIGHTS_FILE,
        "weights_dtype": weights_dtype,
        "weights_sha256": hashlib.sha256(data).hexdigest(),
        "created_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "software_version": app.__version__,
        "torch_version": torch.__version__,
    }
    write_file_atomic(folder / META_FILE, (json.dumps(meta, indent=2, default=_json_default) + "\n").encode())
    log.info("saved model %s (%s, %d px)", folder, net.spec.name, net.spec.input_size_px)
    return folder


def _json_default(o: Any) -> Any:
    if hasattr(o, "tolist"):
        return o.tolist()
    return str(o)


def read_metadata(model_dir: str | os.PathLike) -> dict[str, Any]:
    folder = Path(model_dir)
    path = folder / META_FILE
    if not path.is_file():
        hint = _pickle_hint(folder)
        raise ModelError(
            f"no model in {folder}: {META_FILE} is missing{hint}; train one with "
            f"`python -m app train --dataset DATASET_DIR --out {folder}`"
        )
    try:
        meta = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ModelError(f"{path} is unreadable ({exc}); retrain the model") from exc
    if not isinstance(meta, dict) or meta.get("format") != MODEL_FORMAT:
        raise ModelError(f"{path} is not a {MODEL_FORMAT} metadata file; retrain the model")
    if meta.get("format_version") != MODEL_FORMAT_VERSION:
        raise ModelError(
            f"{path}: model format_version {meta.get('format_version')!r} is not supported "
            f"(this software reads {MODEL_FORMAT_VERSION}); retrain the model with this version"
        )
    return meta


def _pickle_hint(folder: Path) -> str:
    found = sorted(p.name for p in folder.glob("*") if p.suffix in PICKLE_SUFFIXES) if folder.is_dir() else []
    if found:
        return f" (found {', '.join(found)}: pickled weights are refused, they can run code on load)"
    return ""


def check_weights_file(path: Path) -> None:
    """Refuse anything that is not a well-formed safetensors file, without deserialising it."""
    if not path.is_file():
        raise ModelError(
            f"weights {path} are missing{_pickle_hint(path.parent)}; retrain with `python -m app train`"
        )
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(9)
    header_len = struct.unpack("<Q", head[:8])[0] if len(head) >= 8 else 0
    # safetensors: u64 little-endian header length, then a JSON header starting with '{'
    if len(head) == 9 and head[8:9] == b"{" and 0 < header_len <= size - 8:
        return
    if head[:1] == b"\x80" or head[:4] == b"PK\x03\x04":
        kind = "a Python pickle" if head[:1] == b"\x80" else "a zip archive (torch.save, holds a pickle)"
        raise ModelError(
            f"{path} is {kind}, not safetensors; pickles can run code when loaded, so it was refused "
            f"without being opened. Retrain with `python -m app train` to write safetensors weights"
        )
    raise ModelError(f"{path} is not a safetensors file (bad header); it was refused. Retrain the model")


def load_model(
    model_dir: str | os.PathLike,
    input_size_px: int | None = None,
    device: str = "cpu",
    check_calibration: bool = True,
) -> LoadedModel:
    """Load and verify a model folder; ``input_size_px`` is what the caller will feed (checked).
    ``check_calibration=False`` is for refitting the calibration only (app/learn/recalibrate.py)."""
    folder = Path(model_dir)
    meta = read_metadata(folder)
    weights = folder / meta.get("weights_file", WEIGHTS_FILE)
    check_weights_file(weights)
    actual = sha256_file(weights)
    if actual != meta.get("weights_sha256"):
        raise ModelError(
            f"{weights} does not match its metadata (sha256 {actual[:12]}..., recorded "
            f"{str(meta.get('weights_sha256'))[:12]}...): it was changed after training or a save was "
            f"interrupted; retrain the model or restore both files from a copy"
        )
    spec = ArchSpec.from_dict(meta["arch"])
    if input_size_px is not None and int(input_size_px) != spec.input_size_px:
        raise ModelError(
            f"model {folder} takes {spec.input_size_px}x{spec.input_size_px} input, but "
            f"{input_size_px}x{input_size_px} was asked for; retrain with --input-size {input_size_px} "
            f"or use input size {spec.input_size_px}"
        )
    net = build_model(spec)
    try:
        state = load_safetensors_bytes(weights.read_bytes())
        net.load_state_dict(state, strict=True)
    except (SafetensorError, RuntimeError, ValueError) as exc:
        raise ModelError(f"{weights} does not fit architecture {spec.name}: {exc}; retrain") from exc
    net.to(device).eval()
    norm = Normalisation.from_dict(meta["normalisation"])
    problem = calibration_problem(norm) if check_calibration else None
    if problem:
        raise ModelError(
            f"{folder / META_FILE}: the output calibration is not one a fit makes ({problem}); refit it "
            f"with `python -m app calibrate --model {folder}` or retrain the model"
        )
    return LoadedModel(net, spec, norm, meta, folder)


class ModelStore:
    """Models by (object, family) under one root folder (``models/`` by default)."""

    def __init__(self, root: str | os.PathLike = "models"):
        self.root = Path(root)

    def path(self, object_name: str, family: str) -> Path:
        return self.root / object_name / family

    def get(self, object_name: str, family: str, input_size_px: int | None = None) -> LoadedModel:
        folder = self.path(object_name, family)
        if not (folder / META_FILE).is_file():
            have = ", ".join(f"{m['object']}/{m['family']}" for m in self.list_models()) or "none"
            raise ModelError(
                f"no model for object {object_name!r}, family {family!r}: {folder / META_FILE} is "
                f"missing{_pickle_hint(folder)} (models in {self.root}: {have}); train one with "
                f"`python -m app train --dataset DATASET_DIR --object {object_name} --family {family}`"
            )
        return load_model(folder, input_size_px=input_size_px)

    def list_models(self) -> list[dict[str, Any]]:
        """Every ``<object>/<family>/model.json`` under the root, with its metadata (unverified)."""
        out = []
        for meta_path in sorted(self.root.glob(f"*/*/{META_FILE}")):
            family_dir = meta_path.parent
            try:
                meta = read_metadata(family_dir)
            except ModelError as exc:
                log.warning("skipping %s: %s", family_dir, exc)
                continue
            out.append(
                {
                    "object": family_dir.parent.name,
                    "family": family_dir.name,
                    "path": str(family_dir),
                    "metadata": meta,
                }
            )
        return out
