"""Collection regions derived from the trial condition contain where the object can be (property test
over random profiles), and the planar region covers the coarse stage's measured residual."""

from __future__ import annotations

import numpy as np
import pytest
from trial_records import record

from app.config import load_profile
from app.control.collection import offset_to_pose
from app.control.grasping.view import draw_in_view, view_from_tcp
from app.control.p0 import make_p0, pregrasp_pose_above
from app.control.trials.log import TrialLog
from app.workflows.regions import derive_region, placement_offsets_m

CUBE = np.array([0.05, 0.05, 0.05])


def p0_for(profile):
    obj = np.array([*profile.scene.object_xy_m, 0.025, np.pi, 0.0, 0.0])
    obj[3:] = 0.0
    pose = pregrasp_pose_above(obj, profile.teach.pregrasp_height_m)
    return make_p0("cube", pose, 0.03, 100.0, extra={"object_pose_in_base": obj.tolist()})


@pytest.mark.parametrize("case", range(12))
def test_the_derived_cone_region_contains_every_placement_the_condition_can_draw(case):
    rng = np.random.default_rng(case)
    placement = "view" if case % 3 else "near"
    profile = load_profile("sim").with_overrides(
        {
            "trials": {
                "placement": placement,
                "start_height_m": float(rng.uniform(0.08, 0.16)),
                "start_offset_m": float(rng.uniform(0.0, 0.03)),
                "object_offset_m": float(rng.uniform(0.005, 0.05)),
            },
            "camera": {
                "hfov_deg": float(rng.uniform(45.0, 70.0)),
                "mount_tilt_deg": float(rng.uniform(5, 20)),
            },
        },
        "property test",
    )
    p0 = p0_for(profile)
    region = derive_region(profile, "cone", p0, CUBE)
    cfg = profile.with_overrides({region.section: region.changes}, "derived").collect.cone
    half = cfg.side_m / 2
    assert cfg.height_max_m >= profile.trials.start_height_m and region.why.startswith("cone:")
    t = profile.trials
    for _ in range(40):  # trials: a start offset, then a placement as the runner draws it
        start_offset = rng.uniform(-t.start_offset_m, t.start_offset_m, 2)
        if placement == "view":
            start = offset_to_pose(p0.pose, np.array([*start_offset, t.start_height_m, 0.0]))
            xy = draw_in_view(rng, view_from_tcp(profile, start), CUBE, 0.0, t.view_margin_m)
            moved = xy - np.asarray(p0.extra["object_pose_in_base"][:2])
        else:
            moved = rng.uniform(-t.object_offset_m, t.object_offset_m, 2)
        relative = moved - start_offset  # where the true P0 lies from the start pose, in x and y
        assert np.all(np.abs(relative) <= half), (relative, half)


def test_the_view_region_is_the_cameras_not_a_hand_set_square():
    profile = load_profile("sim")
    offsets = placement_offsets_m(profile, p0_for(profile), CUBE)
    assert np.ptp(offsets[:, 0]) > 0.25 and np.ptp(offsets[:, 1]) > 0.15  # about +-17 cm in x


def test_the_planar_region_covers_the_coarse_residual_and_rotation_the_yaw_range(tmp_path):
    log = tmp_path / "t.jsonl"
    with TrialLog(log) as trials:
        for i, mm in enumerate([2.0, 3.0, 4.0, 9.0]):
            trials.append(record(i, "success", coarse_mm=mm))
    profile = load_profile("sim").with_overrides({"trials": {"yaw_range_deg": 45.0}}, "test")
    region = derive_region(profile, "planar-rot", p0_for(profile), CUBE, residual_log=log)
    assert region.changes["side_m"] >= 2 * 0.0088 and "p99" in region.why
    assert region.changes["yaw_range_deg"] >= 45.0
    plain = derive_region(profile, "planar", p0_for(profile), CUBE)
    assert plain.changes == {} and "--residuals-from" in plain.why


def test_collect_says_the_region_it_derived_and_a_resume_keeps_it(tmp_path):
    import json

    from c2f_fixtures import cli

    from app.dataset import open_dataset
    from app.workflows.dataset_runs import read_run_meta

    data = tmp_path / "data"
    code, out = cli(["teach", "--object", "cube", "--from-object", "--data-root", str(data)])
    assert code == 0, out
    run = tmp_path / "run"
    code, out = cli(["collect", "--object", "cube", "--family", "cone", "--samples", "20", "--derive-region",
                     "--data-root", str(data), "--out", str(run), "--json"])  # fmt: skip
    assert code == 0, out
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["region"].startswith("cone:") and "start grid" in summary["region"]
    meta = read_run_meta(run)
    derived = {o["key"]: o["value"] for o in meta["profile_overrides"] if o["reason"].startswith("derived")}
    assert derived["collect.cone.side_m"] > 0.3  # the paper's view region, not the profile's 5 cm
    code, out = cli(["collect", "--resume", str(run), "--samples", "40", "--data-root", str(data), "--json"])
    assert code == 0, out  # the same profile hash: the derived region came back from the run's meta
    assert len(open_dataset(run).rows) == 40
