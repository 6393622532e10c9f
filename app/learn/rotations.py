"""Batched rotation math for the learning code (numpy for labels/metrics, torch for the heads).

Quaternions are w-first ``[w, x, y, z]``. The network can represent rotation three ways:
- ``quat``: 4 numbers normalised on output; q and -q are the same rotation, so the loss takes the
  smaller of the two errors (targets are canonical, w >= 0).
- ``rot6d``: the first two columns of the rotation matrix, made orthonormal by Gram-Schmidt
  (Zhou et al. 2019): continuous, no sign ambiguity.
- ``yaw``: (sin, cos) of the angle about the tool z axis, for data whose rotations are (nearly) pure
  z rotations; any tilt in the labels is ignored by this head.
- ``yaw/k``: the yaw head for an object that looks (and grasps) the same every 360/k degrees (a cube:
  ``yaw/4``): (sin k yaw, cos k yaw). The images at +45 and -45 deg of a cube are alike while their
  plain yaw labels differ by 90 deg, so a plain head learns their mean near the ends of the range; this
  target turns with the symmetry, and the decoded yaw is the nearest equivalent turn, in
  (-180/k, 180/k] deg. ``[train] yaw_symmetry_deg`` sets k.
"""

from __future__ import annotations

import numpy as np
import torch

REPRESENTATIONS = {"quat": 4, "rot6d": 6, "yaw": 2}  # and yaw/k, the yaw head with a symmetry
# A small rotation error theta gives a component MSE of theta^2/16 for the quaternion, theta^2/3 for
# the 6D columns and theta^2/2 for (sin, cos): these factors bring the other heads to the quaternion's
# scale, so the paper's 0.01 weighs rotation against translation the same way for every head.
LOSS_SCALE = {"quat": 1.0, "rot6d": 3.0 / 16.0, "yaw": 2.0 / 16.0}


def yaw_order(representation: str) -> int:
    """k of a yaw head (``yaw``: 1, ``yaw/k``: k); 0 for the other heads."""
    if representation == "yaw":
        return 1
    if representation.startswith("yaw/") and representation[4:].isdigit() and int(representation[4:]) >= 1:
        return int(representation[4:])
    if representation in REPRESENTATIONS:
        return 0
    raise ValueError(f"unknown rotation representation {representation!r}")


def yaw_representation(symmetry_deg: float) -> str:
    """The yaw head for an object symmetric every ``symmetry_deg`` (0 or 360: none)."""
    if symmetry_deg <= 0 or symmetry_deg >= 360:
        return "yaw"
    order = 360.0 / symmetry_deg
    if abs(order - round(order)) > 1e-6:
        raise ValueError(f"a yaw symmetry of {symmetry_deg} deg does not divide 360 deg")
    return f"yaw/{round(order)}"


def head_size(representation: str) -> int:
    """Outputs of the rotation head."""
    return 2 if yaw_order(representation) else REPRESENTATIONS[representation]


def symmetry_rad(representation: str) -> float:
    """The turn after which a ``yaw/k`` head's object looks the same (2 pi / k); 2 pi for others."""
    k = yaw_order(representation)
    return 2.0 * np.pi / k if k else 2.0 * np.pi


def nearest_equivalent(q_true: np.ndarray, q_pred: np.ndarray, representation: str) -> np.ndarray:
    """The true rotations turned about z by the multiple of the head's symmetry that brings them nearest
    the predictions: a cube's label of -44 deg is +46 deg as well, and a prediction of +45 is right.
    Unchanged for heads without a symmetry."""
    q_true = canonical_quats(q_true)
    if yaw_order(representation) <= 1:
        return q_true
    step = symmetry_rad(representation)
    diff = yaw_of_quats(q_pred) - yaw_of_quats(q_true)
    return canonical_quats(quat_multiply(q_true, z_quats(np.round(diff / step) * step)))


def z_quats(angle_rad: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions of turns by ``angle_rad`` about z."""
    half = np.asarray(angle_rad, dtype=np.float64) / 2
    zeros = np.zeros_like(half)
    return np.stack([np.cos(half), zeros, zeros, np.sin(half)], axis=-1)


def canonical_quats(q_wxyz: np.ndarray) -> np.ndarray:
    """Normalise (N, 4) quaternions and flip each to the w >= 0 hemisphere."""
    q = np.asarray(q_wxyz, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (..., 4) w-first quaternions."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=np.float64), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=np.float64), -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return np.asarray(q, dtype=np.float64) * np.array([1.0, -1.0, -1.0, -1.0])


def quats_to_rotvecs(q_wxyz: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions -> (N, 3) rotation vectors (axis * angle, angle in [0, pi])."""
    q = canonical_quats(q_wxyz)
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    # angle / s -> 2 as s -> 0; guard the division for exact identities
    factor = np.where(s > 1e-12, angle / np.maximum(s, 1e-12), 2.0)
    return q[..., 1:] * factor


def quats_to_matrices(q_wxyz: np.ndarray) -> np.ndarray:
    q = canonical_quats(q_wxyz)
    w, x, y, z = np.moveaxis(q, -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def matrices_to_quats(rot: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices -> (N, 4) canonical quaternions.

    Computes |w|, |x|, |y|, |z| candidates and builds each quaternion from its largest component
    (Shepperd), which stays accurate for every angle, 180 degrees included.
    """
    m = np.asarray(rot, dtype=np.float64).reshape(-1, 3, 3)
    m00, m11, m22 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    diag = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], 1)
    big = np.argmax(diag, axis=1)
    s = 2.0 * np.sqrt(np.maximum(diag[np.arange(len(m)), big], 1e-12))
    d21, d02, d10 = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]
    s01, s02, s12 = m[:, 0, 1] + m[:, 1, 0], m[:, 0, 2] + m[:, 2, 0], m[:, 1, 2] + m[:, 2, 1]
    candidates = np.stack(
        [
            np.stack([0.25 * s, d21 / s, d02 / s, d10 / s], 1),
            np.stack([d21 / s, 0.25 * s, s01 / s, s02 / s], 1),
            np.stack([d02 / s, s01 / s, 0.25 * s, s12 / s], 1),
            np.stack([d10 / s, s02 / s, s12 / s, 0.25 * s], 1),
        ],
        1,
    )
    return canonical_quats(candidates[np.arange(len(m)), big])


def yaw_of_quats(q_wxyz: np.ndarray) -> np.ndarray:
    """Angle about the z axis of the rotated x axis (exact for pure z rotations), radians."""
    rot = quats_to_matrices(q_wxyz)
    return np.arctan2(rot[..., 1, 0], rot[..., 0, 0])


def encode_rotation(q_wxyz: np.ndarray, representation: str) -> np.ndarray:
    """Training targets (N, k) for the rotation head from (N, 4) label quaternions."""
    q = canonical_quats(q_wxyz)
    if representation == "quat":
        return q
    if representation == "rot6d":
        rot = quats_to_matrices(q)
        return np.concatenate([rot[..., :, 0], rot[..., :, 1]], axis=-1)
    k = yaw_order(representation)
    if k:
        yaw = k * yaw_of_quats(q)
        return np.stack([np.sin(yaw), np.cos(yaw)], axis=-1)
    raise ValueError(f"unknown rotation representation {representation!r}")


def decode_rotation(head: np.ndarray, representation: str, yaw_gain: float = 1.0) -> np.ndarray:
    """(N, k) rotation-head outputs -> (N, 4) canonical unit quaternions; the yaw head's angle is
    multiplied by ``yaw_gain`` (the output calibration, app/learn/calibration.py)."""
    head = np.asarray(head, dtype=np.float64)
    if representation == "quat":
        return canonical_quats(head)
    if representation == "rot6d":
        return matrices_to_quats(gram_schmidt_np(head))
    k = yaw_order(representation)
    if k:
        return canonical_quats(z_quats(np.arctan2(head[..., 0], head[..., 1]) / k * yaw_gain))
    raise ValueError(f"unknown rotation representation {representation!r}")


def gram_schmidt_np(six: np.ndarray) -> np.ndarray:
    a, b = six[..., :3], six[..., 3:6]
    c0 = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b - np.sum(c0 * b, axis=-1, keepdims=True) * c0
    c1 = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.stack([c0, c1, np.cross(c0, c1)], axis=-1)


def rotation_loss(pred: torch.Tensor, target: torch.Tensor, representation: str) -> torch.Tensor:
    """Per-sample MSE between the raw head and its target; sign-invariant for quaternions.

    The loss sees the raw head (normalisation happens on output, in ``decode_rotation``): a loss
    through the normalisation scales gradients by 1/|head|, which swamped the translation when tried.
    """
    err = ((pred - target) ** 2).mean(dim=-1)
    if representation == "quat":
        err = torch.minimum(err, ((pred + target) ** 2).mean(dim=-1))
    k = yaw_order(representation)
    # (sin k yaw, cos k yaw) moves k times as fast as the yaw: k^2 in the MSE, taken back out here
    scale = LOSS_SCALE["yaw"] / k**2 if k else LOSS_SCALE[representation]
    return err * scale
