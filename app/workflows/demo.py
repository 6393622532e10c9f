"""The end-to-end demo on the twin: teach P0 -> collect planar + cone -> train both -> trials -> table.

``run_demo(profile, out_dir, sizes)`` does the whole pipeline in one folder (the CLI's ``demo`` command
and the TUI call it); ``progress(text)`` gets one line per step. Nothing goes to ``models/`` unless
``install_models_root`` is given. The demo runs the profile with :data:`DEMO_SETTINGS` on top: a
smaller data region, faster capture speeds and the training recipe that learns in minutes on a CPU
(coordconv + batch norm, 32 px input, Adam at 1e-3, one torch thread); the shipped models under
``models/`` were trained this way (``python -m app demo --install-models``). ``with_yaw`` (``demo
--yaw``) adds :data:`DEMO_YAW_SETTINGS`: the rotation families planar-rot / cone-rot, the yaw head, the
finger mask, objects placed with a random yaw.
"""

from __future__ import annotations

import dataclasses
import logging
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.cell_factory import profile_for_object
from app.config.schema import train_config_for
from app.control.collection import FAMILY_FIELDS
from app.control.p0 import P0
from app.control.trials import TrialOptions
from app.errors import ConfigError
from app.workflows.collect import collect_dataset
from app.workflows.demo_plots import plot_convergence, stage_offsets_mm
from app.workflows.p0_store import p0_path
from app.workflows.paths import Paths
from app.workflows.teach import teach
from app.workflows.train import train
from app.workflows.trials import TrialsOutcome, run_trials

log = logging.getLogger(__name__)

Progress = Callable[[str], None]


@dataclass(frozen=True)
class DemoSizes:
    """How big a demo run is; the settings that do not change with size live in DEMO_SETTINGS."""

    name: str
    planar_samples: int
    cone_samples: int
    epochs: int
    trials: int
    early_stop_patience_epochs: int = 6
    planar_rot_samples: int = 0  # the --yaw variant's datasets (0: as many as planar / cone)
    cone_rot_samples: int = 0
    rot_epochs: int = 0  # the --yaw variant's epoch cap and patience (0: as the plain families');
    rot_patience_epochs: int = 0  # the yaw keeps improving longer, and its validation loss is noisier

    def samples(self, family: str) -> int:
        """Dataset size of a family (planar, planar-rot, cone, cone-rot)."""
        plain = self.planar_samples if family.startswith("planar") else self.cone_samples
        rot = self.planar_rot_samples if family.startswith("planar") else self.cone_rot_samples
        return (rot or plain) if family.endswith("-rot") else plain


PRESETS = {
    "default": DemoSizes(
        "default", planar_samples=1300, cone_samples=2750, epochs=20, trials=50,
        planar_rot_samples=4000, cone_rot_samples=5700, rot_epochs=60, rot_patience_epochs=10,
    ),
    "quick": DemoSizes(
        "quick", planar_samples=300, cone_samples=480, epochs=10, trials=10,
        planar_rot_samples=400, cone_rot_samples=600,
    ),
    "tiny": DemoSizes("tiny", planar_samples=100, cone_samples=150, epochs=2, trials=1),  # tests only
}  # fmt: skip

# The twin's gripper fingers in the wrist image (x0, y0, x1, y1 fractions; measured at 100 mm opening:
# x 0-0.22 and 0.78-0.99, y 0.70-0.99). Blanked for the network: under the world-fixed light their
# shading turns with the tool, a yaw cue that is absent when the object turns instead
# (bench/bench_yaw_transfer.py). The plain families do without: a translation does not change it.
TWIN_FINGERS = (0.0, 0.68, 0.24, 1.0, 0.76, 0.68, 1.0, 1.0)

# section -> field -> value, applied over the profile (recorded in the summary)
DEMO_SETTINGS: dict[str, dict[str, Any]] = {
    "motion": {"period_s": 0.008},  # the twin's fast clock: fewer cycles per simulated second
    "collect.planar": {"side_m": 0.05, "rows": 5, "speed_mps": 0.04},
    "collect.cone": {
        "side_m": 0.05,
        "grid": 3,
        "heights": 3,
        "height_min_m": 0.04,
        "height_max_m": 0.13,
        "speed_mps": 0.15,
    },
    "train": {
        "batch_size": 16,
        "lr": 1e-3,
        "arch": "paper+coordconv+bn",
        "input_size_px": 32,
        "lr_patience_epochs": 3,
        "cpu_threads": 1,
    },
    "controller": {
        "coarse_speed_mps": 0.1,
        "refine_speed_mps": 0.05,
        "descend_speed_mps": 0.12,
        "coarse_dz_tolerance_m": 0.02,
        "refine_tolerance_m": 0.003,
        "lift_m": 0.06,
        "hold_s": 0.3,
    },
    "trials": {"start_height_m": 0.12, "start_offset_m": 0.02, "object_offset_m": 0.015},
}

# --yaw: the rotation families (planar-rot refines, cone-rot approaches), objects placed with a random
# yaw inside the trained +- 30 deg, and the yaw head (no tilt to learn: the tool stays vertical)
DEMO_YAW_SETTINGS: dict[str, dict[str, Any]] = {
    "collect.planar_rot": {
        "side_m": 0.05, "rows": 5, "speed_mps": 0.04, "rot_speed_radps": 0.6, "yaw_range_deg": 30.0,
    },
    "collect.cone_rot": {
        "side_m": 0.05, "grid": 3, "heights": 3, "height_min_m": 0.04, "height_max_m": 0.13,
        "speed_mps": 0.15, "rot_speed_radps": 0.6, "yaw_range_deg": 30.0, "yaw_steps": 5,
    },
    "controller": {"coarse_family": "cone-rot", "refine_family": "planar-rot"},
    "trials": {"yaw_range_deg": 20.0},
    "train": {"arch": "paper+coordconv+bn+yaw", "tool_mask": TWIN_FINGERS},
    # Per family, on top of [train] (held-out yaw error, bench/RESULTS.md): the rotation families need
    # the finer input (cube planar-rot 0.0248 rad at 32 px, 0.0169 at 48; prism cone-rot 0.038 -> 0.021),
    # and the coarse stage's yaw the rotation loss weighed up (cube cone-rot 0.027 rad at the paper's
    # 0.01, 0.016-0.018 at 0.1; its translation median goes from 1.8 to 2.8-3.2 mm, inside 4 mm).
    "family_train.planar_rot": {"input_size_px": 48},
    "family_train.cone_rot": {"input_size_px": 48, "rotation_loss_weight": 0.1},
}  # fmt: skip


def _changed(cfg: Any, base: Any) -> dict[str, Any]:
    """The fields of dataclass ``cfg`` that differ from ``base``'s."""
    return {
        f.name: getattr(cfg, f.name)
        for f in dataclasses.fields(cfg)
        if getattr(cfg, f.name) != getattr(base, f.name)
    }


def _replace_path(obj: Any, dotted: str, values: dict[str, Any]) -> Any:
    head, _, rest = dotted.partition(".")
    inner = getattr(obj, head)
    new_inner = _replace_path(inner, rest, values) if rest else dataclasses.replace(inner, **values)
    return dataclasses.replace(obj, **{head: new_inner})


def demo_profile(
    profile: Any, sizes: DemoSizes, object_name: str | None = None, with_yaw: bool = False
) -> Any:
    """The profile with DEMO_SETTINGS (and DEMO_YAW_SETTINGS), the run's sizes and (optionally) another
    scene object."""
    if profile.kind != "sim":
        raise ConfigError(
            f"the demo runs on the twin only; profile {profile.name!r} has kind = {profile.kind!r}: "
            'use --profile sim (or a profile with kind = "sim")'
        )
    for dotted, values in [*DEMO_SETTINGS.items(), *(DEMO_YAW_SETTINGS.items() if with_yaw else [])]:
        profile = _replace_path(profile, dotted, values)
    for family, section in FAMILY_FIELDS.items():
        profile = _replace_path(profile, f"collect.{section}", {"samples": sizes.samples(family)})
    epochs, patience = sizes.epochs, sizes.early_stop_patience_epochs
    if with_yaw:
        epochs, patience = sizes.rot_epochs or epochs, sizes.rot_patience_epochs or patience
    profile = _replace_path(profile, "train", {"epochs": epochs, "early_stop_patience_epochs": patience})
    return profile_for_object(profile, object_name)


def _collect(profile: Any, paths: Paths, family: str, n: int, out: Path, stop: threading.Event) -> dict:
    outcome = collect_dataset(profile, paths, profile.scene.object, family, samples=n, out=out, cancel=stop)
    result = outcome.result
    if not result.complete:
        raise ConfigError(f"collecting {family} stopped at {result.samples}/{n} samples (stopped by request)")
    return {"dir": str(out), "samples": result.samples, "seconds": round(result.seconds, 2)}


def _train(profile: Any, paths: Paths, family: str, dataset_dir: Path, stop: threading.Event) -> dict:
    obj = profile.scene.object
    outcome = train(
        profile, paths, [dataset_dir], object_name=obj, family=family, cancel=stop,
        metadata={"trained_by": "python -m app demo"},
    )  # fmt: skip
    result, model_dir = outcome.result, outcome.model_dir
    m = result.val_metrics
    return {
        "dir": str(model_dir),
        "best_epoch": result.best_epoch,
        "epochs_run": result.epochs_run,
        "stopped_reason": result.stopped_reason,
        "val_translation_error_mean_m": m["translation_error_m"]["mean"],
        "val_rotation_error_mean_rad": m["rotation_error_rad"]["mean"],
        "loss_curve": str(model_dir / "loss_curve.png"),
    }


def install_models(model_dirs: dict[str, Path], models_root: Path, object_name: str) -> list[str]:
    """Copy weights + metadata (+ loss curve) of each family into ``models_root/object/family``."""
    installed = []
    for family, src in model_dirs.items():
        dst = Path(models_root) / object_name / family
        dst.mkdir(parents=True, exist_ok=True)
        for name in ("model.safetensors", "model.json", "loss_curve.png"):
            if (src / name).is_file():
                shutil.copy2(src / name, dst / name)
        installed.append(str(dst))
    return installed


def run_demo(
    profile: Any,
    out_dir: Path | str,
    sizes: DemoSizes,
    progress: Progress | None = None,
    stop_event: threading.Event | None = None,
    install_models_root: Path | str | None = None,
) -> dict[str, Any]:
    """Run the whole pipeline into ``out_dir``; returns the summary (every path it lists exists)."""
    say = progress or (lambda text: log.info("%s", text))
    stop = stop_event or threading.Event()
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise ConfigError(f"{out} is not empty: give another --out folder (the demo never overwrites a run)")
    started = time.monotonic()
    obj = profile.scene.object
    paths = Paths(out / "data", out / "models", out / "trials")
    timings: dict[str, float] = {}

    def step(name: str, fn: Callable[[], Any]) -> Any:
        t0 = time.monotonic()
        value = fn()
        timings[name] = round(time.monotonic() - t0, 2)
        say(f"{name}: done in {timings[name]:.1f} s (total {time.monotonic() - started:.0f} s)")
        return value

    say(f"demo ({sizes.name}) in {out}: object {obj}, profile {profile.name}")
    p0 = step("teach", lambda: teach(profile, paths, obj, from_object=True).p0)
    datasets, models = {}, {}
    families = (profile.controller.refine_family, profile.controller.coarse_family)
    for family in families:
        n = sizes.samples(family)
        say(f"collect {family}: {n} samples")
        ds = out / "datasets" / obj / family
        datasets[family] = step(
            f"collect_{family}", lambda f=family, n=n, ds=ds: _collect(profile, paths, f, n, ds, stop)
        )
    for family in families:
        say(f"train {family}: up to {profile.train.epochs} epochs")
        ds = out / "datasets" / obj / family
        models[family] = step(f"train_{family}", lambda f=family, ds=ds: _train(profile, paths, f, ds, stop))
    options = TrialOptions(
        n=sizes.trials, seed=profile.trials.seed, yaw_range_deg=profile.trials.yaw_range_deg
    )
    log_path = out / "trials" / "trials.jsonl"
    say(f"trials: {sizes.trials}")

    def on_trial(p: Any) -> None:
        say(f"trial {p.index + 1}/{p.n}: {p.outcome}{f' ({p.failure_kind})' if p.failure_kind else ''}")

    title = f"demo ({sizes.name}) {obj}"
    trials = step(
        "trials",
        lambda: run_trials(
            profile, paths, obj, options, log_path=log_path, cancel=stop, progress=on_trial, title=title
        ),
    )
    return _finish(out, sizes, profile, p0, datasets, models, trials, timings, started, install_models_root)


def _finish(
    out: Path,
    sizes: DemoSizes,
    profile: Any,
    p0: P0,
    datasets: dict,
    models: dict,
    trials: TrialsOutcome,
    timings: dict,
    started: float,
    install_models_root: Path | str | None,
) -> dict[str, Any]:
    summary, records = trials.summary, trials.records
    title = f"demo ({sizes.name}) {p0.object_name}: {summary['trials']} trials"
    plot_path = out / "plots" / "convergence.png"
    convergence = plot_convergence(stage_offsets_mm(records), plot_path, title)
    curves = {}
    for family, info in models.items():
        curve = out / "plots" / f"loss_{family}.png"
        if Path(info["loss_curve"]).is_file():
            shutil.copy2(info["loss_curve"], curve)
            curves[family] = str(curve)
    with_yaw = profile.controller.coarse_family.endswith("-rot")  # demo_profile(with_yaw=True) set it
    installed = (
        install_models(
            {f: Path(m["dir"]) for f, m in models.items()}, Path(install_models_root), p0.object_name
        )
        if install_models_root
        else []
    )
    return {
        "ok": True,
        "preset": sizes.name,
        "quick": sizes.name != "default",
        "object": p0.object_name,
        "out_dir": str(out),
        "p0_file": str(p0_path(out / "data", p0.object_name)),
        "datasets": datasets,
        "models": models,
        "trials": {
            **summary,
            "log": str(trials.log_path),
            "summary_md": str(trials.summary_md),
            "summary_csv": str(trials.summary_csv),
            "batch_id": trials.batch_id,
        },
        "convergence": convergence,
        "plots": {"convergence": str(plot_path), **{f"loss_{f}": p for f, p in curves.items()}},
        "installed_models": installed,
        "timings_s": timings,
        "wall_s": round(time.monotonic() - started, 1),
        "with_yaw": with_yaw,
        "settings": DEMO_SETTINGS,
        "yaw_settings": DEMO_YAW_SETTINGS if with_yaw else None,
        "family_train": {f: _changed(train_config_for(profile, f), profile.train) for f in datasets},
        "sizes": dataclasses.asdict(sizes),
    }
