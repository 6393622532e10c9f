"""Each family run on the twin: the stored poses stay in the family's region and the safety box and
cover it (planar spans the square, cone has every height and reaches P0, rot families span the yaw)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest
from helpers_collect_kill import write_profile

from app.cell_factory import guard_cell
from app.config import load_profile
from app.control.collection import trajectories as tr
from app.control.collection.collect import collect
from app.control.p0 import make_p0, pregrasp_pose_above
from app.dataset import check_dataset, open_dataset
from app.sim import build_twin_cell
from app.workflows.dataset_runs import collection_profile, open_writer, render_size_px

TRACK_M = 5e-4  # the simulated arm follows its setpoints within this (and within the region by as much)
TRACK_RAD = 5e-3
# one pass of each small family and a little more
SAMPLES = {"planar": 110, "planar-rot": 190, "cone": 180, "cone-rot": 200}


@pytest.fixture(scope="module")
def profile(tmp_path_factory):
    # the collection default on the twin's fast clock: a 20 ms control period (same paths, less CPU)
    path = write_profile(tmp_path_factory.mktemp("profile"))
    return collection_profile(load_profile(path))


def run_family(profile, family, folder):
    cell = build_twin_cell(profile, image_size_px=render_size_px(profile))
    pose = pregrasp_pose_above(cell.object_pose_in_base(), profile.teach.pregrasp_height_m)
    p0 = make_p0("cube", pose, 0.12, 90.0)
    writer = open_writer(profile, p0, family, SAMPLES[family], 0, folder, folder.parent, "sim")
    try:
        result = collect(guard_cell(cell, profile), profile, p0, family, SAMPLES[family], writer)
    finally:
        writer.close(end=True)
        cell.close()
    assert result.complete and result.clamps == 0 and check_dataset(folder).ok
    ds = open_dataset(folder)
    offsets = np.array([tr.pose_to_offset(p0.pose, p) for p in ds.labels["tcp_pose_in_base"]])
    return ds, offsets, tr.family_config(profile.collect, family)


@pytest.mark.parametrize("family", tr.FAMILIES)
def test_family_stays_inside_its_region_and_the_safety_box(profile, family, tmp_path):
    ds, offsets, cfg = run_family(profile, family, tmp_path / family)
    region = tr.region_of(family, cfg)
    grown = tr.Region(region.half_side_m + TRACK_M, region.z_min_m - TRACK_M, region.z_max_m + TRACK_M,
                      region.yaw_max_rad + TRACK_RAD)  # fmt: skip
    assert all(grown.contains(o) for o in offsets), offsets[[not grown.contains(o) for o in offsets]][:3]
    xyz = ds.labels["tcp_pose_in_base"][:, :3]
    assert np.all(xyz >= profile.safety.workspace_min_m) and np.all(xyz <= profile.safety.workspace_max_m)
    assert np.all(xyz[:, 2] >= profile.safety.min_tcp_height_m)
    half = cfg.side_m / 2
    if family.startswith("planar"):
        assert np.all(np.abs(offsets[:, 2]) <= TRACK_M)  # height fixed
        for axis in (0, 1):  # the zig-zag spans the square
            assert offsets[:, axis].min() <= -half + 1e-3 and offsets[:, axis].max() >= half - 1e-3
    else:
        firsts = offsets[np.flatnonzero(np.diff(ds.labels["segment"], prepend=-1))]
        for height in np.linspace(cfg.height_min_m, cfg.height_max_m, cfg.heights):
            assert np.any(np.abs(firsts[:, 2] - height) <= 1e-3), f"no approach starts at {height} m"
        assert np.min(np.linalg.norm(offsets[:, :3], axis=1)) <= 1e-3  # the approaches reach P0
        assert offsets[:, 0].min() <= -half + 1e-3 and offsets[:, 0].max() >= half - 1e-3
    if family.endswith("-rot"):
        yaw_max = np.radians(cfg.yaw_range_deg)
        # planar-rot sweeps to the range's edges; cone-rot starts are drawn inside each share of the range,
        # so its outermost starts lie in the outer shares
        reach = yaw_max - 0.01 if family == "planar-rot" else yaw_max * (1 - 2 / cfg.yaw_steps)
        assert offsets[:, 3].min() <= -reach and offsets[:, 3].max() >= reach
    else:
        assert np.all(np.abs(offsets[:, 3]) <= TRACK_RAD)
