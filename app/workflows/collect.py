"""Collect: a self-labelled dataset around an object's P0 (or the rest of a stopped run).

The run folder and its metadata come from :mod:`app.workflows.dataset_runs`; the motion, capture and
labels from :mod:`app.control.collection`. A set ``cancel`` brakes the arm to rest and leaves the
dataset valid and resumable. With ``collect.vary_every_segments`` > 0 the run pauses between passes and
asks ``on_vary`` (the CLI's terminal prompt, the TUI's dialog) to have the scene varied.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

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


@dataclass(frozen=True)
class CollectOutcome:
    result: CollectResult
    dir: Path
    target: int  # the samples the run asks for
    object_name: str
    family: str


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


def collect_dataset(
    profile: Profile, paths: Paths, object_name: str, family: str, *, samples: int | None = None,
    seed: int = 0, out: str | os.PathLike | None = None, resume_dir: str | os.PathLike | None = None,
    cell: Cell | None = None, cancel: threading.Event | None = None,
    progress: Callable[[CollectProgress], None] | None = None, profile_arg: str = "sim",
    on_writer: Callable[[Path], None] | None = None, on_vary: VaryCallback | None = None,
) -> CollectOutcome:  # fmt: skip
    """Collect ``samples`` (default: the family's) around the P0 of ``object_name``.

    ``resume_dir`` continues that run (its object, family and size unless ``samples`` says more).
    ``cell``: the caller's open cell (the TUI's); without one a cell of the profile is opened for the
    run, on the collection's own clock period and render size. ``on_writer`` hears the run folder as
    soon as it exists (before the first sample). ``on_vary``: asked between passes when the profile's
    ``collect.vary_every_segments`` is above 0 (without it such a profile is refused before anything opens).
    """
    if resume_dir is not None:
        resumed = resume_settings(resume_dir)
        object_name, family = resumed.object_name, resumed.family
        samples = samples or resumed.samples
    profile = profile_for_object(profile, object_name)  # the twin shows that object
    if cell is None:
        profile = collection_profile(profile)
    n = int(samples or family_config(profile.collect, family).samples)
    if n < 1:
        raise ConfigError(f"samples {n} must be at least 1")
    check_vary(profile, on_vary)
    stop = cancel or threading.Event()
    if cell is not None:
        require_shown_object(cell, object_name)
    p0 = load_p0(
        paths.data_root, object_name, profile_arg=profile_arg
    )  # a missing P0 fails before the cell opens
    if resume_dir is not None:
        writer = resume_writer(profile, p0, Path(resume_dir), family, n)
    else:
        writer = open_writer(
            profile, p0, family, n, seed, None if out is None else Path(out), paths.data_root, profile.kind
        )
    try:
        if on_writer is not None:
            on_writer(Path(writer.dir))
        with cell_for(profile, cell, render_size_px(profile), stop) as c:
            result = collect(c, profile, p0, family, n, writer, progress, stop, on_vary)
    finally:
        writer.close(end=writer.count >= n)
    return CollectOutcome(result, Path(writer.dir), n, object_name, family)
