"""Pose-error metrics as in Johns 2021 (Table 2), numpy only.

- Translation error: Euclidean distance between predicted and true translation, metres.
- Rotation error: the *sum of the absolute angular differences about the three rotation axes*, made
  precise here as follows. The error rotation ``R_err = R_true^T R_pred`` (the prediction seen from the
  true frame) is written as a rotation vector ``e = axis * angle`` (angle in [0, pi]; computed from the
  quaternion ``conj(q_true) * q_pred`` in its w >= 0 hemisphere, so q and -q give the same error).
  The rotation error is ``|e_x| + |e_y| + |e_z|`` radians. For an error about one axis it is that angle;
  unlike differences of Euler angles it has no gimbal lock and no wrap-around at +-pi.
- Accuracy: share of samples with translation error < 5 mm AND rotation error < 0.087 rad (5 degrees).
- A yaw head with a symmetry (``yaw/k``, app/learn/rotations.py) is scored against the true rotation's
  nearest equivalent turn: for a cube, +45 deg is right where the label says -45.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.learn.rotations import (
    nearest_equivalent,
    quat_conjugate,
    quat_multiply,
    quats_to_rotvecs,
    symmetry_rad,
)

ACCURACY_TRANSLATION_M = 0.005
ACCURACY_ROTATION_RAD = 0.087


def translation_errors_m(t_pred_m: np.ndarray, t_true_m: np.ndarray) -> np.ndarray:
    diff = np.asarray(t_pred_m, dtype=np.float64) - np.asarray(t_true_m, dtype=np.float64)
    return np.linalg.norm(diff.reshape(-1, 3), axis=1)


def rotation_errors_rad(q_pred_wxyz: np.ndarray, q_true_wxyz: np.ndarray) -> np.ndarray:
    """Per-sample sum of |per-axis components| of the error rotation vector (see the module note)."""
    q_pred = np.asarray(q_pred_wxyz, dtype=np.float64).reshape(-1, 4)
    q_true = np.asarray(q_true_wxyz, dtype=np.float64).reshape(-1, 4)
    q_err = quat_multiply(quat_conjugate(q_true), q_pred)
    return np.abs(quats_to_rotvecs(q_err)).sum(axis=1)


def summary(values: np.ndarray) -> dict[str, float]:
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return {"mean": float("nan"), "median": float("nan"), "p90": float("nan")}
    return {
        "mean": float(v.mean()),
        "median": float(np.median(v)),
        "p90": float(np.percentile(v, 90)),
    }


def pose_metrics(
    t_pred_m: np.ndarray,
    q_pred_wxyz: np.ndarray,
    t_true_m: np.ndarray,
    q_true_wxyz: np.ndarray,
    representation: str = "quat",
) -> dict[str, Any]:
    """Mean / median / p90 of both errors, accuracy and the sample count (JSON-ready); the rotation
    error modulo the symmetry of ``representation``'s head, if it has one."""
    t_err = translation_errors_m(t_pred_m, t_true_m)
    q_true = nearest_equivalent(np.asarray(q_true_wxyz).reshape(-1, 4), q_pred_wxyz, representation)
    r_err = rotation_errors_rad(q_pred_wxyz, q_true)
    hits = (t_err < ACCURACY_TRANSLATION_M) & (r_err < ACCURACY_ROTATION_RAD)
    return {
        "samples": int(t_err.size),
        "translation_error_m": summary(t_err),
        "rotation_error_rad": summary(r_err),
        "accuracy": float(hits.mean()) if hits.size else float("nan"),
        "accuracy_thresholds": {
            "translation_m": ACCURACY_TRANSLATION_M,
            "rotation_rad": ACCURACY_ROTATION_RAD,
        },
        "rotation_modulo_deg": float(np.degrees(symmetry_rad(representation))),
    }


def label_spread(t_true_m: np.ndarray) -> float:
    """Mean distance of the labels from their mean: the error of always predicting the mean, metres."""
    t = np.asarray(t_true_m, dtype=np.float64).reshape(-1, 3)
    return float(np.linalg.norm(t - t.mean(axis=0), axis=1).mean()) if len(t) else float("nan")
