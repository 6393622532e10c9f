"""Trajectory families: each stays inside its declared region and the safety box, and covers it."""

import dataclasses
import itertools
import json

import numpy as np
import pytest

from app.config import load_profile
from app.control.collection import trajectories as tr
from app.errors import ConfigError, PlanningError
from app.geometry import pose_to_matrix, rotation_angle_between

PROFILE = load_profile("sim")
# A P0 like the twin's default: 12 cm above a cube at (0, -0.45), tool pointing down.
P0 = np.array([0.0, -0.45, 0.145, np.pi, 0.0, 0.0])


def sampled_offsets(segments, per_segment=25):
    return np.array([s.point(f) for s in segments for f in np.linspace(0.0, 1.0, per_segment)])


@pytest.mark.parametrize("family", tr.FAMILIES)
def test_every_family_stays_inside_its_region_and_the_safety_box(family):
    cfg = tr.family_config(PROFILE.collect, family)
    region = tr.region_of(family, cfg)
    tr.check_region_in_workspace(P0, region, PROFILE.safety)  # the default family fits the default box
    lo, hi = np.array(PROFILE.safety.workspace_min_m), np.array(PROFILE.safety.workspace_max_m)
    for pass_index in range(3):
        segments = tr.pass_segments(family, cfg, pass_index, seed=3, first_id=0)
        for offset in sampled_offsets(segments):
            assert region.contains(offset), (family, pass_index, offset)
            p = tr.offset_to_pose(P0, offset)[:3]
            assert np.all(p >= lo) and np.all(p <= hi) and p[2] >= PROFILE.safety.min_tcp_height_m


def test_planar_zigzag_spans_the_square_at_fixed_height_and_orientation():
    cfg = PROFILE.collect.planar
    half = cfg.side_m / 2
    segments = tr.pass_segments("planar", cfg, 0, seed=0, first_id=0)
    points = sampled_offsets(segments)
    assert np.allclose(points[:, 2:], 0.0)  # height and yaw fixed
    assert points[:, 0].min() == pytest.approx(-half) and points[:, 0].max() == pytest.approx(half)
    assert points[:, 1].min() == pytest.approx(-half) and points[:, 1].max() == pytest.approx(half)
    rows = sorted({round(float(s.start[1]), 9) for s in segments if abs(s.end[0] - s.start[0]) > 1e-9})
    assert len(rows) == cfg.rows  # one row per requested line, evenly spaced over the side
    assert np.allclose(np.diff(rows), cfg.side_m / (cfg.rows - 1))
    for a, b in itertools.pairwise(segments):
        assert np.allclose(a.end, b.start)  # one continuous zig-zag: no transit inside a pass
    # every point of the square is near the path: no cell of a 5 mm grid is farther than half a row
    grid = np.stack(np.meshgrid(*[np.linspace(-half, half, 21)] * 2), -1).reshape(-1, 2)
    dense = sampled_offsets(segments, per_segment=400)[:, :2]
    nearest = np.min(np.linalg.norm(grid[:, None, :] - dense[None, :, :], axis=2), axis=1)
    assert nearest.max() <= cfg.side_m / (cfg.rows - 1) / 2 + 1e-3  # + the sampling step


def test_planar_rot_covers_the_yaw_range_independently_of_position():
    cfg = PROFILE.collect.planar_rot
    yaw_max = np.radians(cfg.yaw_range_deg)
    segments = tr.pass_segments("planar-rot", cfg, 0, seed=0, first_id=0)
    points = sampled_offsets(segments)
    assert points[:, 3].min() == pytest.approx(-yaw_max) and points[:, 3].max() == pytest.approx(yaw_max)
    assert np.allclose(points[:, 2], 0.0)
    # yaw must not be a function of x: in each x band both signs of yaw occur
    for band in np.linspace(-cfg.side_m / 2, cfg.side_m / 2, 5)[:-1]:
        inside = points[(points[:, 0] >= band) & (points[:, 0] < band + cfg.side_m / 4)]
        assert inside[:, 3].min() < -yaw_max / 3 and inside[:, 3].max() > yaw_max / 3
    assert abs(np.corrcoef(points[:, 0], points[:, 3])[0, 1]) < 0.5


def test_planar_rot_passes_over_the_same_rows_meet_each_place_at_other_yaws():
    cfg = PROFILE.collect.planar_rot
    yaw_max = np.radians(cfg.yaw_range_deg)
    # passes 0 and 2 both run rows along x; the yaw wave starts at another phase on each pass
    a, b = (sampled_offsets(tr.pass_segments("planar-rot", cfg, k, seed=0, first_id=0)) for k in (0, 2))
    for points in (a, b):
        assert points[:, 3].min() == pytest.approx(-yaw_max) and points[:, 3].max() == pytest.approx(yaw_max)
    dist = np.linalg.norm(a[:, None, :2] - b[None, :, :2], axis=2)  # the same place on both passes ...
    i, j = np.nonzero(dist < 1e-3)
    assert len(i) > 20 and np.median(np.abs(a[i, 3] - b[j, 3])) > np.radians(5)  # ... at another yaw


@pytest.mark.parametrize("family", ["cone", "cone-rot"])
def test_cone_has_every_requested_height_and_approaches_p0(family):
    cfg = tr.family_config(PROFILE.collect, family)
    segments = tr.pass_segments(family, cfg, 0, seed=5, first_id=10)
    assert [s.segment_id for s in segments] == list(range(10, 10 + len(segments)))
    assert len(segments) == cfg.grid**2 * cfg.heights
    starts = np.array([s.start for s in segments])
    heights = sorted({round(float(z), 9) for z in starts[:, 2]})
    assert np.allclose(heights, np.linspace(cfg.height_min_m, cfg.height_max_m, cfg.heights))
    half = cfg.side_m / 2
    assert np.allclose(sorted({round(float(x), 9) for x in starts[:, 0]}), np.linspace(-half, half, cfg.grid))
    for s in segments:
        assert np.allclose(s.end, 0.0)  # every approach ends at P0
    if family == "cone-rot":
        yaw_max = np.radians(cfg.yaw_range_deg)
        stratum = np.floor((starts[:, 3] + yaw_max) / (2 * yaw_max / cfg.yaw_steps)).astype(int)
        assert np.all(np.abs(starts[:, 3]) <= yaw_max)
        # every share of the range is used equally often, and at several heights (yaw not tied to height)
        counts = np.bincount(stratum, minlength=cfg.yaw_steps)
        assert counts.max() - counts.min() <= 1 and len(counts) == cfg.yaw_steps
        for k in range(cfg.yaw_steps):
            assert len({round(float(z), 6) for z in starts[stratum == k, 2]}) > 1
    else:
        assert np.allclose(starts[:, 3], 0.0)


def test_cone_rot_start_yaws_are_uniform_over_the_range_not_a_few_levels():
    cfg = tr.family_config(PROFILE.collect, "cone-rot")
    yaw_max = np.radians(cfg.yaw_range_deg)
    yaws = np.concatenate(
        [[s.start[3] for s in tr.pass_segments("cone-rot", cfg, k, 3, 0)] for k in range(4)]
    )
    assert len(np.unique(np.round(yaws, 9))) == len(yaws)  # no repeated levels
    # evenly spread: each tenth of the range holds about a tenth of the starts, the edges no more
    tenths = np.bincount(np.floor((yaws + yaw_max) / (0.2 * yaw_max)).astype(int).clip(0, 9), minlength=10)
    assert tenths.min() >= 0.5 * len(yaws) / 10 and tenths.max() <= 1.6 * len(yaws) / 10


def test_later_passes_differ_but_are_reproducible():
    for family in tr.FAMILIES:
        cfg = tr.family_config(PROFILE.collect, family)
        first = [s.start for s in tr.pass_segments(family, cfg, 0, 1, 0)]
        second = [s.start for s in tr.pass_segments(family, cfg, 1, 1, 0)]
        again = [s.start for s in tr.pass_segments(family, cfg, 1, 1, 0)]
        assert not np.allclose(np.array(first)[: len(second)], np.array(second)[: len(first)])
        assert np.allclose(second, again)


def test_iter_segments_numbers_across_passes_and_resumes_from_an_id():
    cfg = dataclasses.replace(PROFILE.collect.planar, rows=3)
    per_pass = tr.segments_per_pass("planar", cfg, 0)
    it = tr.iter_segments("planar", cfg, seed=0)
    ids = [next(it).segment_id for _ in range(3 * per_pass)]
    assert ids == list(range(3 * per_pass))
    resumed = tr.iter_segments("planar", cfg, seed=0, from_id=per_pass + 2)
    first = next(resumed)
    reference = tr.pass_segments("planar", cfg, 1, 0, per_pass)[2]
    assert first.segment_id == per_pass + 2 and np.allclose(first.start, reference.start)


def test_offsets_map_to_poses_and_back():
    offset = np.array([0.02, -0.03, 0.05, 0.4])
    pose = tr.offset_to_pose(P0, offset)
    assert np.allclose(tr.pose_to_offset(P0, pose), offset)
    # the yaw is about the tool z axis: the tool z axis stays pointing down
    assert np.allclose(pose_to_matrix(pose)[:3, 2], [0, 0, -1])
    assert rotation_angle_between(pose_to_matrix(pose)[:3, :3], pose_to_matrix(P0)[:3, :3]) == pytest.approx(
        0.4
    )


def test_a_region_outside_the_safety_box_is_refused_with_the_fix():
    low_p0 = P0.copy()
    low_p0[0] = 0.78  # 2 cm inside the box edge: a 10 cm square sticks out
    region = tr.region_of("planar", PROFILE.collect.planar)
    with pytest.raises(PlanningError, match=r"outside the safety box.*side_m"):
        tr.check_region_in_workspace(low_p0, region, PROFILE.safety)


def test_unknown_family_and_inverted_heights_are_config_errors():
    with pytest.raises(ConfigError, match="planar, planar-rot, cone, cone-rot"):
        tr.family_config(PROFILE.collect, "spiral")
    bad = dataclasses.replace(PROFILE.collect.cone, height_min_m=0.2)
    with pytest.raises(ConfigError, match="height_min_m"):
        next(tr.iter_segments("cone", bad, 0))


def test_the_families_are_an_enum_whose_values_are_the_names_profiles_and_the_cli_use():
    assert tr.FAMILIES == ("planar", "planar-rot", "cone", "cone-rot")
    assert [f.value for f in tr.Family] == list(tr.FAMILIES)
    assert tr.FAMILY_FIELDS == {
        "planar": "planar",
        "planar-rot": "planar_rot",
        "cone": "cone",
        "cone-rot": "cone_rot",
    }
    for name in tr.FAMILIES:
        family = tr.Family(name)
        assert family == name and str(family) == name and f"{family}" == name  # a string where one is wanted
        assert json.loads(json.dumps({family: family})) == {name: name}
        assert tr.Family.parse(name) is family and tr.Family.parse(family) is family
        assert family.has_yaw == name.endswith("-rot") and family.is_cone == name.startswith("cone")
        assert family.field == tr.FAMILY_FIELDS[name]
        assert tr.family_config(PROFILE.collect, family) is tr.family_config(PROFILE.collect, name)
    assert [f for f in tr.Family if f.has_yaw] == [tr.Family.PLANAR_ROT, tr.Family.CONE_ROT]
    with pytest.raises(
        ConfigError, match="unknown trajectory family 'spiral': choose one of planar, planar-rot, "
    ):
        tr.Family.parse("spiral")
    with pytest.raises(ConfigError, match="unknown trajectory family 'cone_rot'"):
        tr.family_config(PROFILE.collect, "cone_rot")


def test_a_stage_model_takes_a_family_name_and_knows_whether_it_turns_the_tool():
    from app.control.grasping import StageModel
    from app.control.grasping.checks import LabelRange
    from app.control.grasping.fusion import MeasurementNoise

    def model(family):
        return StageModel(
            family, lambda image: None, LabelRange(-np.ones(3), np.ones(3), 1.0), MeasurementNoise(1, 1)
        )

    assert model("planar-rot").family is tr.Family.PLANAR_ROT and model("planar-rot").with_yaw
    assert not model(tr.Family.CONE).with_yaw and model("cone").info()["family"] == "cone"
    with pytest.raises(ConfigError, match="unknown trajectory family 'synthetic'"):
        model("synthetic")
