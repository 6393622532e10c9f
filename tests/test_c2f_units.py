"""Coarse-to-fine pieces without the twin: fusion, prediction sanity checks, the servo box, stage policies."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.config import load_profile
from app.control.grasping.checks import LabelRange, ServoBox, check_correction, label_range_of_model
from app.control.grasping.fusion import ConstantTargetFilter, MeasurementNoise, TargetEstimator
from app.control.grasping.stages import CoarsePolicy, RefinePolicy, oriented_target
from app.errors import ConfigError, ModelError
from app.geometry import matrix_to_pose, pose_to_matrix, rot_z, rotvec_to_quat, yaw_of

TOOL_DOWN = np.diag([1.0, -1.0, -1.0])
RANGES = {"t_x_m": [-0.02, 0.02], "t_y_m": [-0.02, 0.03], "t_z_m": [0.0, 0.09], "angle_deg": [0.0, 10.0]}


def pose(xyz, yaw=0.0) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = TOOL_DOWN @ rot_z(yaw)
    t[:3, 3] = xyz
    return matrix_to_pose(t)


@pytest.fixture(scope="module")
def profile():
    return load_profile("sim")


def test_fusion_averages_noise_down_with_the_expected_variance():
    rng = np.random.default_rng(1)
    truth = np.array([-0.45, -0.1, 0.145])
    noise = MeasurementNoise(sigma_m=0.004, sigma_rad=0.03)
    fused_err, single_err = [], []
    for _ in range(200):
        f = ConstantTargetFilter(noise)
        for _ in range(16):
            m = pose(truth + rng.normal(0, noise.sigma_m, 3), rng.normal(0, noise.sigma_rad))
            out = f.update(m)
        fused_err.append(out[:3] - truth)
        single_err.append(m[:3] - truth)
    fused_std = np.std(np.array(fused_err), axis=0)
    assert np.allclose(fused_std, noise.sigma_m / 4.0, rtol=0.25)  # sigma / sqrt(16)
    assert np.allclose(f.std[:3], noise.sigma_m / 4.0)
    assert np.mean(np.abs(fused_err)) < 0.4 * np.mean(np.abs(single_err))


def test_fusion_yaw_wraps_across_pi_and_keeps_the_tool_down():
    f = ConstantTargetFilter(MeasurementNoise(0.001, 0.01))
    f.update(pose([0, 0, 0.2], math.pi - 0.01))
    out = f.update(pose([0, 0, 0.2], -math.pi + 0.01))  # the same direction, across the wrap
    r = pose_to_matrix(out)[:3, :3]
    assert abs(abs(yaw_of(r @ TOOL_DOWN.T)) - math.pi) < 1e-6
    assert np.allclose(r[:, 2], [0, 0, -1], atol=1e-9)


def test_fusion_of_a_symmetric_head_takes_equivalent_turns_as_one_measurement():
    """A cube's model (yaw/4) may say +44 deg on one frame and -46 deg on the next: one target, a quarter
    turn apart; with the plain circle they would average to -1 deg, a 45 deg miss."""
    a, b = math.radians(44.0), math.radians(-46.0)
    cube = ConstantTargetFilter(MeasurementNoise(0.001, 0.01, yaw_period_rad=math.pi / 2))
    cube.update(pose([0, 0, 0.2], a))
    fused = yaw_of(TOOL_DOWN.T @ pose_to_matrix(cube.update(pose([0, 0, 0.2], b)))[:3, :3])
    assert abs(fused - a) < 1e-6
    plain = ConstantTargetFilter(MeasurementNoise(0.001, 0.01))
    plain.update(pose([0, 0, 0.2], a))
    averaged = yaw_of(TOOL_DOWN.T @ pose_to_matrix(plain.update(pose([0, 0, 0.2], b)))[:3, :3])
    assert abs(averaged - math.radians(-1.0)) < 1e-6


def test_estimator_without_fusion_passes_the_latest_measurement_through():
    est = TargetEstimator(False, MeasurementNoise(0.004, 0.03))
    est.update(pose([0.0, 0.0, 0.2]))
    latest = pose([0.01, 0.0, 0.2])
    assert np.allclose(est.update(latest), latest)
    fused = TargetEstimator(True, MeasurementNoise(0.004, 0.03))
    fused.update(pose([0.0, 0.0, 0.2]))
    assert fused.update(latest)[0] == pytest.approx(0.005)


def test_measurement_noise_comes_from_the_validation_errors():
    meta = {
        "eval": {"validation": {"translation_error_m": {"mean": 0.008}, "rotation_error_rad": {"mean": 0.04}}}
    }
    noise = MeasurementNoise.from_metadata(meta)
    assert noise.sigma_m == pytest.approx(0.008 / (2 * math.sqrt(2 / math.pi)))
    assert noise.sigma_rad == pytest.approx(0.04 / math.sqrt(2 / math.pi))
    assert MeasurementNoise.from_metadata({}).sigma_m > 0


def test_check_correction_refuses_nan_huge_and_non_unit_rotations():
    limits = LabelRange.from_ranges(RANGES).widened(0.25, 0.005, math.radians(5))
    q = rotvec_to_quat([0, 0, 0.05])
    assert check_correction([0.01, 0.0, 0.05], q, limits) is None
    assert "non-finite" in check_correction([np.nan, 0.0, 0.05], q, limits)
    assert "non-finite" in check_correction([0.0, 0.0, 0.05], [np.nan, 0, 0, 1], limits)
    huge = check_correction([0.5, 0.0, 0.05], q, limits)
    assert "t_x = 500.0 mm is outside the model's label range" in huge
    assert "label range" in check_correction([0.0, 0.0, 0.05], rotvec_to_quat([0, 0, 1.0]), limits)
    assert "unit quaternion" in check_correction([0.0, 0.0, 0.05], [2.0, 0, 0, 0], limits)
    # the margin: 25 % of the 40 mm x span is 10 mm beyond the recorded range
    assert check_correction([0.029, 0.0, 0.05], q, limits) is None
    assert check_correction([0.031, 0.0, 0.05], q, limits) is not None


def test_label_range_comes_from_metadata_or_the_recorded_datasets(tmp_path):
    assert np.allclose(label_range_of_model({"label_ranges": RANGES}).t_max_m, [0.02, 0.03, 0.09])
    assert np.allclose(
        label_range_of_model({"datasets": {"label_ranges": RANGES}}).t_min_m, [-0.02, -0.02, 0]
    )
    from app.learn.synthetic import write_synthetic_dataset

    ds = write_synthetic_dataset(
        tmp_path / "ds", segments=2, frames_per_segment=3, t_range_m=(0.01, 0.02, 0.01)
    )
    from_data = label_range_of_model({"datasets": {"paths": [str(ds)]}})
    assert np.all(from_data.t_max_m <= [0.01, 0.02, 0.01]) and np.all(
        from_data.t_min_m >= [-0.01, -0.02, -0.01]
    )
    with pytest.raises(ModelError, match="cannot sanity-check"):
        label_range_of_model({"datasets": {"paths": [str(tmp_path / "gone")]}}, "models/cube/cone")


def test_servo_box_is_the_workspace_cut_to_the_region_around_p0(profile):
    p0 = pose([-0.45, -0.1, 0.145])
    box = ServoBox.around_p0(p0, profile.controller, profile.safety)
    c = profile.controller
    assert np.allclose(box.lo_m, [-0.45 - c.box_half_side_m, -0.1 - c.box_half_side_m, c.safety_height_m])
    assert np.allclose(
        box.hi_m, [-0.45 + c.box_half_side_m, -0.1 + c.box_half_side_m, 0.145 + c.box_above_p0_m]
    )
    assert box.why_outside([-0.45, -0.1, 0.2]) is None
    assert "outside the safety box" in box.why_outside([-0.45 + c.box_half_side_m + 0.01, -0.1, 0.2])
    assert "not finite" in box.why_outside([np.nan, 0, 0])
    with pytest.raises(ConfigError, match="empty"):
        ServoBox.around_p0(pose([0.85 + c.box_half_side_m, -0.1, 0.145]), profile.controller, profile.safety)


def test_coarse_policy_never_targets_below_the_safety_height(profile):
    policy = CoarsePolicy(profile.controller, with_yaw=False)
    start = pose([-0.45, -0.1, 0.3])
    target = policy.command(pose([-0.44, -0.1, 0.05], yaw=0.3), start)
    assert target[2] == pytest.approx(profile.controller.safety_height_m)
    assert np.allclose(pose_to_matrix(target)[:3, :3], pose_to_matrix(start)[:3, :3])  # no yaw model: no turn
    tol = profile.controller.coarse_dz_tolerance_m
    assert policy.converged(np.array([0.01, 0.0, 0.9 * tol]), np.array([1.0, 0, 0, 0]), start) == "converged"
    assert policy.converged(np.array([0.0, 0.0, 1.1 * tol]), np.array([1.0, 0, 0, 0]), start) is None
    assert policy.reached(pose([0, 0, profile.controller.safety_height_m])) == "safety_height"


def test_refine_policy_needs_k_consecutive_small_corrections(profile):
    policy = RefinePolicy(profile.controller, height_m=0.145, with_yaw=True)
    small, big = np.array([0.001, 0.0, 0.0]), np.array([0.004, 0.0, 0.0])
    q0, q_turned = np.array([1.0, 0, 0, 0]), rotvec_to_quat([0, 0, 0.1])
    k = profile.controller.refine_consecutive
    here, above = pose([-0.45, -0.1, 0.145]), pose([-0.45, -0.1, 0.15])
    results = [policy.converged(small, q0, here) for _ in range(k - 1)]
    assert results == [None] * (k - 1)
    assert policy.converged(big, q0, here) is None  # resets the run
    assert policy.converged(small, q_turned, here) is None  # yaw too large for planar-rot
    assert policy.converged(small, q0, above) is None  # not yet at the refinement height
    assert [policy.converged(small, q0, here) for _ in range(k)][-1] == "converged"
    start = pose([-0.45, -0.1, 0.16])
    target = policy.command(pose([-0.44, -0.11, 0.2], yaw=0.2), start)
    assert np.allclose(target[:3], [-0.44, -0.11, 0.145])
    assert yaw_of(pose_to_matrix(start)[:3, :3].T @ pose_to_matrix(target)[:3, :3]) == pytest.approx(0.2)


def test_oriented_target_turns_about_the_tool_axis_only():
    start = pose([0, 0, 0.2])
    tilted = pose_to_matrix(pose([0, 0, 0.2], 0.1))
    tilted[:3, :3] = tilted[:3, :3] @ np.array(
        [[1, 0, 0], [0, np.cos(0.2), -np.sin(0.2)], [0, np.sin(0.2), np.cos(0.2)]]
    )
    out = pose_to_matrix(oriented_target(np.zeros(3), matrix_to_pose(tilted), start, with_yaw=True))
    assert np.allclose(out[:3, 2], [0, 0, -1], atol=1e-9)  # the tilt is dropped
