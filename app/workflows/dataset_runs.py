"""A collection run's folder and metadata: where it lives, what it records, how it resumes.

One folder per (object, family, run): ``<data root>/datasets/<object>/<family>/<run id>``. The meta
records what makes the run an experiment (profile name + hash, P0, family parameters, camera settings,
seed) so that ``--resume`` can refuse a run collected with other settings (the dataset writer
compares :data:`app.dataset.RESUME_KEYS`).
"""

from __future__ import annotations

import dataclasses
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from app import __version__
from app.config.schema import Profile
from app.control.collection.trajectories import Family, family_config, family_params
from app.control.p0 import P0, check_object_name
from app.dataset import STORAGE_SIZE, DatasetWriter
from app.dataset.format import read_meta
from app.errors import DatasetError
from app.workflows.p0_store import p0_path

LABEL_CONVENTION = (
    "t_xyz_m, q_wxyz: T_tcp_p0 = relative_pose(P_i, P0), P0 seen from the TCP frame at the frame's "
    "capture instant (the correction to execute); metres and a unit quaternion [w, x, y, z] with w >= 0. "
    "tcp_pose_in_base: UR pose [x, y, z, rx, ry, rz] (m, rotation vector) interpolated at "
    "frame_timestamp_s between the arm states at state_timestamps_s (cell clock, s)."
)


def new_run_id() -> str:
    return datetime.now(UTC).strftime("%Y%m%dT%H%M%S.%fZ")[:-4] + "Z"


def default_run_dir(data_root: Path | str, object_name: str, family: str, run_id: str) -> Path:
    return Path(data_root) / "datasets" / check_object_name(object_name) / family / run_id


def render_size_px(profile: Profile) -> tuple[int, int]:
    """The size frames are produced at: on the twin the storage size when ``collect.twin_render`` says
    so (rendering 16x fewer pixels; the stored image differs from a downsampled full frame by < 1 grey
    level on average), else the camera's."""
    if profile.kind == "sim" and profile.collect.twin_render == "storage":
        return (int(STORAGE_SIZE[0]), int(STORAGE_SIZE[1]))
    return (int(profile.camera.width_px), int(profile.camera.height_px))


def collection_profile(profile: Profile) -> Any:
    """The profile a collection runs under. On the twin: ``collect.camera_fps`` (when set, and below the
    camera's) is the camera's rate, so it renders no frame the capture would drop; on the fast clock
    ``collect.twin_control_period_s`` (when set) replaces the control period, so the simulated arm needs
    fewer cycles per frame. A real camera keeps its rate (the capture thins its frames)."""
    if profile.kind != "sim":
        return profile
    fps = profile.collect.camera_fps
    if 0 < fps < profile.camera.fps:
        profile = profile.with_overrides(
            {"camera": {"fps": fps}}, reason="collect.camera_fps: the twin camera's rate while collecting"
        )
    period = profile.collect.twin_control_period_s
    if profile.sim.clock != "fast" or period <= 0:
        return profile
    return profile.with_overrides(
        {"motion": {"period_s": period}}, reason="collect.twin_control_period_s on the twin's fast clock"
    )


def camera_settings(profile: Profile) -> dict[str, Any]:
    settings = {
        k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(profile.camera).items()
    }
    settings["render_size_px"] = list(render_size_px(profile))
    return settings


def run_meta(
    profile: Profile,
    p0: P0,
    family: str,
    n: int,
    seed: int,
    run_id: str,
    data_root: Path | str,
    cell_kind: str,
) -> dict[str, Any]:
    """Everything a dataset records about how it was collected."""
    Family.parse(family)  # ConfigError naming the families
    c = profile.collect
    return {
        "object": p0.object_name,
        "family": family,
        "run_id": run_id,
        "profile_name": profile.name,
        "profile_hash": profile.source_hash,
        "profile_path": profile.source_path,
        "profile_overrides": [o.to_json() for o in profile.source_overrides],  # in profile_hash too
        "p0_pose_in_base": list(p0.pose_in_base),
        "p0": p0.to_json(),
        "p0_file": str(p0_path(data_root, p0.object_name)),
        "family_params": family_params(family_config(c, family)),
        "collect_params": {
            "transit_speed_mps": c.transit_speed_mps,
            "transit_rot_speed_radps": c.transit_rot_speed_radps,
            "state_buffer_cycles": c.state_buffer_cycles,
        },
        "motion": dataclasses.asdict(profile.motion),
        "camera": camera_settings(profile),
        "cell_kind": cell_kind,
        "seed": int(seed),
        "requested_samples": int(n),
        "software_version": __version__,
        "label_convention": LABEL_CONVENTION,
    }


def resume_expectation(profile: Profile, p0: P0, family: str | None, object_name: str) -> dict[str, Any]:
    """The settings a resumed run must match (profile hash, P0, camera, family, object)."""
    return {
        "profile_hash": profile.source_hash,
        "p0_pose_in_base": list(p0.pose_in_base),
        "camera": camera_settings(profile),
        "family": family,
        "object": object_name,
    }


def read_run_meta(dataset_dir: Path | str) -> dict[str, Any]:
    """The meta of a run to resume, with a clear error when the folder is not a collection run."""
    meta = read_meta(Path(dataset_dir))
    missing = [k for k in ("object", "family", "profile_name", "seed", "requested_samples") if k not in meta]
    if missing:
        raise DatasetError(f"{dataset_dir} was not written by `collect` (meta lacks {', '.join(missing)})")
    return meta


def open_writer(
    profile: Profile,
    p0: P0,
    family: str,
    n: int,
    seed: int,
    out_dir: Path | str | None,
    data_root: Path | str,
    cell_kind: str,
) -> DatasetWriter:
    """A new run folder (``out_dir`` or the default under ``data_root``) with the run's meta."""
    run_id = Path(out_dir).name if out_dir else new_run_id()
    path = Path(out_dir) if out_dir else default_run_dir(data_root, p0.object_name, family, run_id)
    if (path / "meta.json").exists():
        raise DatasetError(
            f"{path} already holds a dataset: continue it with `python -m app collect --resume {path}` "
            "or choose another --out folder"
        )
    meta = run_meta(profile, p0, family, n, seed, run_id, data_root, cell_kind)
    return DatasetWriter.create(path, meta)


def resume_writer(profile: Profile, p0: P0, dataset_dir: Path | str, family: str, n: int) -> DatasetWriter:
    """Reopen a run; refused (DatasetError naming every difference) when the settings changed."""
    writer = DatasetWriter.resume(dataset_dir, resume_expectation(profile, p0, family, p0.object_name))
    writer.meta["requested_samples"] = int(n)  # a resume may ask for more than the first run did
    return writer
