"""Collect: a self-labelled dataset around an object's P0 (or the rest of a stopped run).

The run folder and its metadata come from :mod:`app.workflows.dataset_runs`; the motion, capture and
labels from :mod:`app.control.collection`. A set ``cancel`` brakes the arm to rest and leaves the
dataset valid and resumable. With ``collect.vary_every_segments`` > 0 the run pauses between passes and
asks ``on_vary`` (the CLI's terminal prompt, the TUI's dialog) to have the scene varied.
"""

from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.cell_factory import profile_for_object
from app.config.schema import Profile
from app.control.collection import (
    CollectProgress,
    CollectResult,
    VaryCallback,
    check_vary,
    collect,
    family_config,
)
from app.errors import ConfigError
from app.hw.contracts import Cell
from app.scale import ScaleOptions, ScaleProgress
from app.workflows.cells import cell_for, require_shown_object
from app.workflows.dataset_runs import (
    collection_profile,
    open_writer,
    read_run_meta,
    render_size_px,
    resume_writer,
)
from app.workflows.p0_store import load_p0
from app.workflows.paths import Paths
from app.workflows.regions import derive_region

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CollectOutcome:
    result: CollectResult
    dir: Path
    target: int  # the samples the run asks for
    object_name: str
    family: str
    region: str | None = None  # what the region derivation decided and why (None: the profile's region)


@dataclass(frozen=True)
class ResumeSettings:
    """What a stopped run says about itself (its object, family, size, seed and profile)."""

    object_name: str
    family: str
    samples: int
    seed: int
    profile: str  # its profile file when it is still there, else its name
    vary_every: int | None = None  # collect.vary_every_segments when an override set it (--vary-every)


VARY_KEY = "collect.vary_every_segments"


def with_vary_every(profile: Profile, every: int, reason: str) -> Profile:
    """The profile pausing every ``every`` segments for the operator to vary the scene (0 = never)."""
    return profile.with_overrides({"collect": {"vary_every_segments": int(every)}}, reason=reason)


def resume_settings(run_dir: str | os.PathLike) -> ResumeSettings:
    meta = read_run_meta(Path(run_dir))
    path = meta.get("profile_path")
    profile = path if path and Path(path).is_file() else meta["profile_name"]
    vary = [o["value"] for o in meta.get("profile_overrides") or () if o.get("key") == VARY_KEY]
    return ResumeSettings(
        meta["object"], meta["family"], int(meta["requested_samples"]), int(meta["seed"]), str(profile),
        int(vary[-1]) if vary else None,
    )  # fmt: skip


DERIVED = "derived region"


def object_size_m(profile: Profile, object_name: str) -> np.ndarray:
    """The object's extents for the region: the twin's object, or on the real cell a cube of
    ``trials.object_width_mm`` (the operator's measure)."""
    if profile.kind == "sim":
        from app.sim.scene_objects import object_spec

        return np.asarray(object_spec(object_name).size_m, dtype=float)
    width = profile.trials.object_width_mm / 1e3
    if width <= 0:
        raise ConfigError(
            "a region derived from the trial condition needs the object's size: set trials.object_width_mm "
            "(mm across the fingers), or keep the profile's region (collect.derive_region = false)"
        )
    return np.full(3, width)


def with_recorded_region(profile: Profile, run_dir: Path) -> Profile:
    """The profile with the region a run derived when it started (recorded in its meta), so the resume
    continues the same paths."""
    meta = read_run_meta(run_dir)
    changes: dict[str, dict[str, Any]] = {}
    for o in meta.get("profile_overrides") or ():
        if str(o.get("reason", "")).startswith(DERIVED):
            section, _, key = str(o["key"]).rpartition(".")
            changes.setdefault(section, {})[key] = o["value"]
    return profile.with_overrides(changes, reason=f"{DERIVED}: as the run derived it") if changes else profile


def collect_dataset(
    profile: Profile, paths: Paths, object_name: str, family: str, *, samples: int | None = None,
    seed: int = 0, out: str | os.PathLike | None = None, resume_dir: str | os.PathLike | None = None,
    cell: Cell | None = None, cancel: threading.Event | None = None,
    progress: Callable[[CollectProgress], None] | None = None, profile_arg: str = "sim",
    on_writer: Callable[[Path], None] | None = None, on_vary: VaryCallback | None = None,
    derive: bool | None = None, residual_log: str | os.PathLike | None = None,
    scale: ScaleOptions | None = None, on_scale: Callable[[ScaleProgress], None] | None = None,
) -> CollectOutcome:  # fmt: skip
    """Collect ``samples`` (default: the family's) around the P0 of ``object_name``.

    ``resume_dir`` continues that run (its object, family and size unless ``samples`` says more).
    ``cell``: the caller's open cell (the TUI's); without one a cell of the profile is opened for the
    run, on the collection's own clock period and render size. ``on_writer`` hears the run folder as
    soon as it exists (before the first sample). ``on_vary``: asked between passes when the profile's
    ``collect.vary_every_segments`` is above 0 (without it such a profile is refused before anything opens).
    ``derive`` (default ``collect.derive_region``): size the family's region from the trial condition
    (``app.workflows.regions``; ``residual_log``: a trial log whose coarse errors size the planar
    families); the outcome's ``region`` says what was derived and why. A resumed run keeps its region.
    ``scale`` (``--workers`` / ``--ray-address``): collect in shards on Ray workers, each on its own
    twin (:mod:`app.scale.collect_shards`; ``on_scale`` hears the workers); a run collected so is
    resumed so, and one collected in one process without it.
    """
    if resume_dir is not None:
        check_resume_sharding(Path(resume_dir), scale)
        resumed = resume_settings(resume_dir)
        object_name, family = resumed.object_name, resumed.family
        samples = samples or resumed.samples
    profile = profile_for_object(profile, object_name)  # the twin shows that object
    if cell is None:
        profile = collection_profile(profile)
    n = int(samples or family_config(profile.collect, family).samples)
    if n < 1:
        raise ConfigError(f"samples {n} must be at least 1")
    if scale is not None:
        check_scalable(profile, cell)
    check_vary(profile, on_vary)
    stop = cancel or threading.Event()
    if cell is not None:
        require_shown_object(cell, object_name)
    p0 = load_p0(
        paths.data_root, object_name, profile_arg=profile_arg
    )  # a missing P0 fails before the cell opens
    region = None
    if resume_dir is not None:
        profile = with_recorded_region(profile, Path(resume_dir))
    elif profile.collect.derive_region if derive is None else derive:
        region = derive_region(
            profile,
            family,
            p0,
            object_size_m(profile, object_name),
            None if residual_log is None else Path(residual_log),
        )
        log.info("collection region: %s", region.why)
        if region.changes:
            profile = profile.with_overrides(
                {region.section: region.changes}, reason=f"{DERIVED}: {region.why}"
            )
    if resume_dir is not None:
        writer = resume_writer(profile, p0, Path(resume_dir), family, n)
    else:
        writer = open_writer(
            profile, p0, family, n, seed, None if out is None else Path(out), paths.data_root, profile.kind
        )
    try:
        if on_writer is not None:
            on_writer(Path(writer.dir))
        if scale is None:
            with cell_for(profile, cell, render_size_px(profile), stop) as c:
                result = collect(c, profile, p0, family, n, writer, progress, stop, on_vary)
        else:
            result = collect_on_workers(profile, p0, family, n, writer, scale, progress, stop, on_scale)
    finally:
        writer.close(end=writer.count >= n)
    return CollectOutcome(
        result, Path(writer.dir), n, object_name, family, None if region is None else region.why
    )


def check_scalable(profile: Profile, cell: Cell | None) -> None:
    """Workers collect on twins of their own, without anyone to vary the scene: refuse what needs more."""
    if profile.kind != "sim":
        raise ConfigError(
            f"--workers / --ray-address collect on twins, and profile {profile.name!r} is a real cell "
            "(one arm cannot be in several places): collect without them"
        )
    if cell is not None:
        raise ConfigError("a collection on workers opens its own twins: pass no cell (or no workers)")
    every = profile.collect.vary_every_segments
    if every > 0:
        raise ConfigError(
            f"collect.vary_every_segments = {every} pauses for an operator, which workers cannot: pass "
            '--vary-every 0 (on the twin, [randomize] per = "segment" varies the scene instead)'
        )


def check_resume_sharding(run_dir: Path, scale: ScaleOptions | None) -> None:
    """A run collected in shards continues in shards (its next samples are a shard's), and a run of one
    process in one process (its next samples continue the single twin's path)."""
    from app.scale.collect_shards import shard_segments

    segments = shard_segments(read_run_meta(run_dir))
    if scale is None and segments is not None:
        raise ConfigError(
            f"{run_dir} was collected on workers in shards of {segments} segments: resume it with "
            "--workers N (any N gives the same dataset)"
        )
    if scale is not None and segments is None:
        raise ConfigError(
            f"{run_dir} was collected in one process: resume it without --workers / --ray-address"
        )


def collect_on_workers(
    profile: Profile, p0: Any, family: str, n: int, writer: Any, scale: ScaleOptions,
    progress: Callable[[CollectProgress], None] | None, stop: threading.Event,
    on_scale: Callable[[ScaleProgress], None] | None,
) -> CollectResult:  # fmt: skip
    from app.scale.collect_shards import collect_sharded
    from app.scale.engine import Engine

    engine = Engine(scale)
    try:
        return collect_sharded(engine, profile, p0, family, n, writer, scale, progress, stop, on_scale)
    finally:
        engine.close()
