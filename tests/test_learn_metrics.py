"""Metrics and rotation math on hand-computed cases (q vs -q, the per-axis angular sum, wrap-around)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from app.learn.metrics import label_spread, pose_metrics, rotation_errors_rad, summary, translation_errors_m
from app.learn.rotations import (
    decode_rotation,
    encode_rotation,
    matrices_to_quats,
    quat_multiply,
    quats_to_matrices,
    rotation_loss,
    yaw_of_quats,
    yaw_representation,
)


def axis_angle_quat(axis, angle):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def test_translation_error_is_euclidean_distance():
    err = translation_errors_m([[0.003, 0.004, 0.0], [0.0, 0.0, 0.0]], [[0.0, 0.0, 0.0], [0.0, 0.0, -0.002]])
    np.testing.assert_allclose(err, [0.005, 0.002], atol=1e-12)


@pytest.mark.parametrize(
    ("q_pred", "q_true", "expected"),
    [
        (axis_angle_quat([0, 0, 1], 0.1), IDENTITY, 0.1),  # one axis: the angle itself
        (axis_angle_quat([1, 0, 0], -0.05), IDENTITY, 0.05),  # absolute value
        (axis_angle_quat([1, 1, 0], 0.1), IDENTITY, 0.1 * math.sqrt(2)),  # 0.0707 about x + 0.0707 about y
        (axis_angle_quat([1, 2, 2], 0.3), IDENTITY, 0.3 * 5 / 3),  # axis (1,2,2)/3: 0.1 + 0.2 + 0.2
        (axis_angle_quat([0, 0, 1], 3.1), axis_angle_quat([0, 0, 1], -3.1), 2 * math.pi - 6.2),  # wraps
        (axis_angle_quat([0, 0, 1], math.pi), IDENTITY, math.pi),
    ],
)
def test_rotation_error_per_axis_sum(q_pred, q_true, expected):
    assert rotation_errors_rad(q_pred, q_true)[0] == pytest.approx(expected, abs=1e-9)


def test_rotation_error_ignores_quaternion_sign():
    q = axis_angle_quat([0.3, -0.5, 0.8], 0.4)
    assert rotation_errors_rad(-q, q)[0] == pytest.approx(0.0, abs=1e-7)
    other = axis_angle_quat([0, 0, 1], 0.2)
    assert rotation_errors_rad(-other, IDENTITY)[0] == pytest.approx(0.2, abs=1e-9)


def test_rotation_error_is_measured_in_the_true_frame():
    q_true = axis_angle_quat([0, 0, 1], 0.7)
    q_pred = quat_multiply(q_true, axis_angle_quat([1, 0, 0], 0.05))  # a tilt about the true x axis
    assert rotation_errors_rad(q_pred, q_true)[0] == pytest.approx(0.05, abs=1e-9)


def test_accuracy_needs_both_thresholds():
    q_small = axis_angle_quat([0, 0, 1], 0.05)
    q_big = axis_angle_quat([0, 0, 1], 0.1)
    t_pred = np.array([[0.004, 0, 0], [0.006, 0, 0], [0.001, 0, 0]])
    metrics = pose_metrics(
        t_pred, np.stack([q_small, IDENTITY, q_big]), np.zeros((3, 3)), np.tile(IDENTITY, (3, 1))
    )
    assert metrics["accuracy"] == pytest.approx(1 / 3)
    assert metrics["samples"] == 3
    assert metrics["translation_error_m"]["mean"] == pytest.approx(0.011 / 3)
    assert metrics["rotation_error_rad"]["median"] == pytest.approx(0.05)


def test_summary_and_label_spread():
    s = summary(np.arange(1.0, 11.0))
    assert (s["mean"], s["median"], s["p90"]) == pytest.approx((5.5, 5.5, 9.1))
    assert label_spread([[0.01, 0, 0], [-0.01, 0, 0]]) == pytest.approx(0.01)


@pytest.mark.parametrize("representation", ["quat", "rot6d"])
def test_rotation_heads_round_trip(representation):
    rng = np.random.default_rng(3)
    q = rng.normal(size=(50, 4))
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    back = decode_rotation(encode_rotation(q, representation), representation)
    assert rotation_errors_rad(back, q).max() < 1e-9


def test_yaw_head_round_trip_and_half_turn():
    q = np.stack([axis_angle_quat([0, 0, 1], a) for a in (-3.0, -0.4, 0.0, 0.4, 3.0)])
    back = decode_rotation(encode_rotation(q, "yaw"), "yaw")
    assert rotation_errors_rad(back, q).max() < 1e-9
    half_turn = quats_to_matrices(axis_angle_quat([1, 0, 0], math.pi)[None])
    assert rotation_errors_rad(matrices_to_quats(half_turn), axis_angle_quat([1, 0, 0], math.pi))[0] < 1e-6


def test_a_symmetric_yaw_head_gives_the_alike_ends_of_the_range_one_target():
    """A cube's images at +45 and -45 deg are alike: the yaw/4 head's targets for them are equal (the
    plain head's differ), the decoded yaw is the nearest equivalent turn, and the metrics score it so."""
    assert yaw_representation(90) == "yaw/4" and yaw_representation(0) == yaw_representation(360) == "yaw"
    with pytest.raises(ValueError, match="does not divide"):
        yaw_representation(70)
    ends = np.stack([axis_angle_quat([0, 0, 1], math.radians(a)) for a in (45.0, -45.0)])
    assert np.allclose(*encode_rotation(ends, "yaw/4"), atol=1e-12)
    assert not np.allclose(*encode_rotation(ends, "yaw"), atol=1e-3)
    yaws = np.radians([-44.0, -20.0, 0.0, 30.0, 44.0])
    q = np.stack([axis_angle_quat([0, 0, 1], a) for a in yaws])
    back = decode_rotation(encode_rotation(q, "yaw/4"), "yaw/4")
    assert np.allclose(yaw_of_quats(back), yaws, atol=1e-9)
    # a label of -44 deg and a prediction of +46 deg (decoded as -44): right modulo 90, 90 deg off raw
    label = axis_angle_quat([0, 0, 1], math.radians(-44))[None]
    pred = axis_angle_quat([0, 0, 1], math.radians(46))[None]
    t = np.zeros((1, 3))
    assert pose_metrics(t, pred, t, label, "yaw/4")["rotation_error_rad"]["median"] < 1e-9
    assert pose_metrics(t, pred, t, label)["rotation_error_rad"]["median"] == pytest.approx(math.pi / 2)
    assert pose_metrics(t, pred, t, label, "yaw/4")["rotation_modulo_deg"] == pytest.approx(90.0)
    # the loss is on the yaw's scale, not k times it: a 0.01 rad miss costs what it costs the plain head
    small = axis_angle_quat([0, 0, 1], 0.01)[None]
    plain = rotation_loss(torch.tensor(encode_rotation(small, "yaw")), torch.tensor([[0.0, 1.0]]), "yaw")
    four = rotation_loss(torch.tensor(encode_rotation(small, "yaw/4")), torch.tensor([[0.0, 1.0]]), "yaw/4")
    assert float(four[0]) == pytest.approx(float(plain[0]), rel=1e-3)


def test_quaternion_loss_is_sign_invariant():
    target = torch.tensor([[0.9, 0.1, -0.3, 0.3]])
    target = target / target.norm()
    assert float(rotation_loss(-target, target, "quat")[0]) == pytest.approx(0.0, abs=1e-12)
    assert float(rotation_loss(-target, target, "rot6d")[0]) > 0.1  # other heads have no such symmetry
