"""The end-to-end demo on the twin: teach P0 -> collect planar + cone -> train both -> trials -> table.

``run_demo(profile, out_dir, sizes)`` does the whole pipeline in one folder (the CLI's ``demo`` command
and the TUI call it); ``progress(text)`` gets one line per step. Nothing goes to ``models/`` unless
``install_models_root`` is given. The demo runs the profile with its recipe on top, the tables of
``profiles/demo-recipe.toml`` (:data:`RECIPE`): a smaller data region, faster capture speeds and the
training recipe that learns in minutes on a CPU (coordconv + batch norm, 32 px input, Adam at 1e-3, one
torch thread); the shipped models under ``models/`` were trained this way (``python -m app demo
--install-models``). ``with_yaw`` (``demo --yaw``) adds ``profiles/demo-recipe-yaw.toml``
(:data:`YAW_RECIPE`): the rotation families planar-rot / cone-rot, the yaw head, the finger mask,
objects placed with a random yaw. The recipe, the run's sizes and the object go on through
``Profile.with_overrides``: validated as the loader validates, and recorded in the profile's provenance.
"""

from __future__ import annotations

import dataclasses
import logging
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from app.cell_factory import profile_for_object
from app.config.loader import profile_tables
from app.config.schema import Profile, train_config_for
from app.control.collection import FAMILY_FIELDS
from app.control.p0 import P0
from app.control.trials import TrialOptions
from app.errors import ConfigError
from app.scale import ScaleOptions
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
    """How big a demo run is; the settings that do not change with size live in the recipe profiles."""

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
        "default", planar_samples=2000, cone_samples=6000, epochs=20, trials=50,
        planar_rot_samples=4000, cone_rot_samples=5700, rot_epochs=60, rot_patience_epochs=10,
    ),
    "quick": DemoSizes(
        "quick", planar_samples=300, cone_samples=480, epochs=10, trials=10,
        planar_rot_samples=400, cone_rot_samples=600,
    ),
    "tiny": DemoSizes("tiny", planar_samples=100, cone_samples=150, epochs=2, trials=1),  # tests only
}  # fmt: skip

# the recipe's profiles (names in profiles/): their own tables go over the demo's --profile
RECIPE = "demo-recipe"
YAW_RECIPE = "demo-recipe-yaw"  # --yaw, after RECIPE
ROT_FAMILY_TABLES = ("family_train.planar_rot", "family_train.cone_rot")


def _changed(cfg: Any, base: Any) -> dict[str, Any]:
    """The fields of dataclass ``cfg`` that differ from ``base``'s."""
    return {
        f.name: getattr(cfg, f.name)
        for f in dataclasses.fields(cfg)
        if getattr(cfg, f.name) != getattr(base, f.name)
    }


def recipe_tables(with_yaw: bool = False) -> dict[str, dict[str, dict[str, Any]]]:
    """Recipe profile name -> its tables (section -> key -> value), in the order the demo applies them."""
    names = (RECIPE, YAW_RECIPE) if with_yaw else (RECIPE,)
    return {name: profile_tables(name) for name in names}


def size_changes(sizes: DemoSizes, with_yaw: bool) -> dict[str, dict[str, Any]]:
    """The run's sizes as profile changes: every family's dataset size, the epoch cap and patience (with
    ``with_yaw`` the rotation families' too, which the recipe sets per family)."""
    changes: dict[str, dict[str, Any]] = {
        f"collect.{section}": {"samples": sizes.samples(family)} for family, section in FAMILY_FIELDS.items()
    }
    epochs, patience = sizes.epochs, sizes.early_stop_patience_epochs
    if with_yaw:
        epochs, patience = sizes.rot_epochs or epochs, sizes.rot_patience_epochs or patience
    run = {"epochs": epochs, "early_stop_patience_epochs": patience}
    changes["train"] = run
    if with_yaw:
        changes |= {table: run for table in ROT_FAMILY_TABLES}
    return changes


def demo_profile(
    profile: Profile, sizes: DemoSizes, object_name: str | None = None, with_yaw: bool = False
) -> Any:
    """The profile with the demo's recipe (and its --yaw part), the run's sizes and (optionally) another
    scene object on top, each recorded in its provenance (``source_overrides``, ``source_hash``)."""
    if profile.kind != "sim":
        raise ConfigError(
            f"the demo runs on the twin only; profile {profile.name!r} has kind = {profile.kind!r}: "
            'use --profile sim (or a profile with kind = "sim")'
        )
    for name, tables in recipe_tables(with_yaw).items():
        profile = profile.with_overrides(tables, reason=f"the demo's recipe, profiles/{name}.toml")
    profile = profile.with_overrides(size_changes(sizes, with_yaw), reason=f"demo preset {sizes.name!r}")
    profile = profile_for_object(profile, object_name)
    return with_object_symmetry(profile) if with_yaw else profile


def with_object_symmetry(profile: Profile) -> Profile:
    """The profile whose yaw heads learn the yaw modulo the twin object's symmetry (the turn after which
    its image and its grasp both repeat: the cube's 90 deg), unless it sets ``[train] yaw_symmetry_deg``
    itself; the other objects keep the plain yaw."""
    from app.sim.scene_objects import object_spec

    symmetry = float(object_spec(profile.scene.object).label_yaw_symmetry_deg)
    if profile.train.yaw_symmetry_deg > 0 or not 0 < symmetry < 360:
        return profile
    return profile.with_overrides(
        {"train": {"yaw_symmetry_deg": symmetry}},
        reason=f"the {profile.scene.object}'s symmetry: the yaw heads learn the yaw modulo {symmetry:g} deg",
    )


def trial_profile(profile: Profile, condition: Profile) -> Profile:
    """``profile`` (the demo's) with the trial condition's ``[randomize]``: the recipe's randomised scenes
    are the collection's (a new one per segment, training seeds); trials show the condition's scenes
    (bench-paper's one scene, bench-shifted's unseen seeds)."""
    if profile.randomize == condition.randomize:
        return profile
    scenes = {f.name: getattr(condition.randomize, f.name) for f in dataclasses.fields(condition.randomize)}
    return profile.with_overrides(
        {"randomize": scenes},
        reason=f"trials in the scenes of {condition.name!r} (the recipe's [randomize] is the collection's)",
    )


def _collect(
    profile: Profile, paths: Paths, family: str, n: int, out: Path, stop: threading.Event,
    scale: ScaleOptions | None = None,
) -> dict:  # fmt: skip
    obj = profile.scene.object
    outcome = collect_dataset(profile, paths, obj, family, samples=n, out=out, cancel=stop, scale=scale)
    result = outcome.result
    if not result.complete:
        raise ConfigError(f"collecting {family} stopped at {result.samples}/{n} samples (stopped by request)")
    return {"dir": str(out), "samples": result.samples, "seconds": round(result.seconds, 2)}


def _train(profile: Profile, paths: Paths, family: str, dataset_dir: Path, stop: threading.Event) -> dict:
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
    profile: Profile,
    out_dir: Path | str,
    sizes: DemoSizes,
    progress: Progress | None = None,
    stop_event: threading.Event | None = None,
    install_models_root: Path | str | None = None,
    condition: Profile | None = None,
    scale: ScaleOptions | None = None,
) -> dict[str, Any]:
    """Run the whole pipeline into ``out_dir``; returns the summary (every path it lists exists).
    ``condition``: the profile the demo's was made from (:func:`demo_profile`); the trials show its
    scenes (:func:`trial_profile`). ``scale``: the collections on Ray workers (``--workers``)."""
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
        collect_it = partial(_collect, profile, paths, family, n, ds, stop, scale)
        datasets[family] = step(f"collect_{family}", collect_it)
    for family in families:
        say(f"train {family}: up to {profile.train.epochs} epochs")
        ds = out / "datasets" / obj / family
        models[family] = step(f"train_{family}", partial(_train, profile, paths, family, ds, stop))
    trial_cell = profile if condition is None else trial_profile(profile, condition)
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
            trial_cell, paths, obj, options, log_path=log_path, cancel=stop, progress=on_trial, title=title
        ),
    )
    say(f"blind baseline: {sizes.trials} trials at the taught P0, no camera (it should fail)")
    blind_options = dataclasses.replace(options, mode="blind", batch_id=f"{options.batch_id}-blind")
    blind = step(
        "blind",
        lambda: run_trials(
            trial_cell, paths, obj, blind_options, log_path=out / "trials" / "blind.jsonl", cancel=stop,
            title=f"{title}: blind baseline",
        ),
    )  # fmt: skip
    result = _finish(out, sizes, profile, p0, datasets, models, trials, timings, started, install_models_root)
    result["blind"] = {**blind.summary, "log": str(blind.log_path), "summary_md": str(blind.summary_md)}
    return result


def _finish(
    out: Path,
    sizes: DemoSizes,
    profile: Profile,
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
        "settings": profile_tables(RECIPE),
        "yaw_settings": profile_tables(YAW_RECIPE) if with_yaw else None,
        "family_train": {f: _changed(train_config_for(profile, f), profile.train) for f in datasets},
        "sizes": dataclasses.asdict(sizes),
    }
