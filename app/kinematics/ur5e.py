"""UR5e forward and analytic inverse kinematics (standard DH, UR's published parameters).

``forward(q)`` gives the flange pose T_base_flange exactly as the UR controller computes it (no
calibration offsets). ``inverse`` solves the 8 closed-form branches and keeps the one nearest the
current joints, so a path never flips shoulder, elbow or wrist on its own.
"""

from __future__ import annotations

import math

import numpy as np

from app.errors import PlanningError

DH_D = np.array([0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996])
DH_A = np.array([0.0, -0.425, -0.3922, 0.0, 0.0, 0.0])
DH_ALPHA = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])
JOINT_LIMITS_RAD = np.array([[-2 * np.pi, 2 * np.pi]] * 6)
JOINT_LIMITS_RAD[2] = [-np.pi, np.pi]  # the elbow is limited to +-180 deg on a UR5e

# Closer than this to a singular configuration is refused (sin of the wrist angle, metres, cos of elbow).
WRIST_SINGULAR = 1e-3
SHOULDER_SINGULAR_M = 1e-4
REACH_MARGIN = 1e-9
# The same-branch shortcut is trusted only for small changes; larger ones compare all eight branches.
FAST_PATH_MAX_RAD = 0.5


def _dh(theta: float, i: int) -> np.ndarray:
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(DH_ALPHA[i]), np.sin(DH_ALPHA[i])
    return np.array(
        [
            [ct, -st * ca, st * sa, DH_A[i] * ct],
            [st, ct * ca, -ct * sa, DH_A[i] * st],
            [0.0, sa, ca, DH_D[i]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def forward_all(q: np.ndarray) -> list[np.ndarray]:
    """T_base_link_i for i = 1..6 (the last is the flange)."""
    out, t = [], np.eye(4)
    for i in range(6):
        t = t @ _dh(float(q[i]), i)
        out.append(t)
    return out


def forward(q: np.ndarray) -> np.ndarray:
    """T_base_flange (4x4) for joint vector q."""
    t = np.eye(4)
    for i in range(6):
        t = t @ _dh(float(q[i]), i)
    return t


def _inv(t: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = t[:3, :3].T
    out[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return out


def _branch(t06: np.ndarray, shoulder: int, wrist: int, elbow: int) -> tuple[list[float] | None, str]:
    """One closed-form branch (signs +-1 pick shoulder, wrist and elbow), in scalar math for speed.

    Derivation (standard DH of the UR family): the wrist centre p5 = p - d6*z6 fixes joint 1; the
    flange position along joint 1's normal fixes joint 5; the flange axes fix joint 6; the parallel
    joints 2, 3, 4 then reduce to a planar two-link arm (joints 2, 3) plus their angle sum (joint 4).
    """
    d1, d4, d5, d6 = DH_D[0], DH_D[3], DH_D[4], DH_D[5]
    a2, a3 = DH_A[1], DH_A[2]
    (nx, ox, ax, px), (ny, oy, ay, py), (nz, oz, az, pz) = t06[0], t06[1], t06[2]
    wx, wy = px - d6 * ax, py - d6 * ay
    r = math.hypot(wx, wy)
    if r < d4 + SHOULDER_SINGULAR_M:
        return None, "shoulder"
    th1 = math.atan2(wy, wx) + shoulder * math.acos(d4 / r) + math.pi / 2
    s1, c1 = math.sin(th1), math.cos(th1)
    c5 = (px * s1 - py * c1 - d4) / d6
    if abs(c5) > 1.0 + 1e-9:
        return None, "wrist out of reach"
    th5 = wrist * math.acos(max(-1.0, min(1.0, c5)))
    s5 = math.sin(th5)
    if abs(s5) < WRIST_SINGULAR:
        return None, "wrist singularity (joint 5 near 0 or 180 deg)"
    c5 = math.cos(th5)
    th6 = math.atan2((-ox * s1 + oy * c1) / s5, (nx * s1 - ny * c1) / s5)
    s6, c6 = math.sin(th6), math.cos(th6)
    # Direction of frame 4's x axis in base: R06 * (c5c6, -c5s6, -s5); its angle in frame 1 is th2+th3+th4.
    vx = c5 * c6 * nx - c5 * s6 * ox - s5 * ax
    vy = c5 * c6 * ny - c5 * s6 * oy - s5 * ay
    vz = c5 * c6 * nz - c5 * s6 * oz - s5 * az
    th234 = math.atan2(vz, c1 * vx + s1 * vy)
    s234, c234 = math.sin(th234), math.cos(th234)
    # Frame 4's origin: back from the wrist centre along joint 5's axis z4 = (c1 s234, s1 s234, -c234).
    p4x = px - d6 * ax - d5 * c1 * s234
    p4y = py - d6 * ay - d5 * s1 * s234
    p4z = pz - d6 * az + d5 * c234
    x1, y1 = c1 * p4x + s1 * p4y, p4z - d1
    c3 = (x1 * x1 + y1 * y1 - a2 * a2 - a3 * a3) / (2 * a2 * a3)
    if abs(c3) > 1.0 - REACH_MARGIN:
        return None, "out of reach (elbow fully stretched)"
    th3 = elbow * math.acos(c3)
    th2 = math.atan2(y1, x1) - math.atan2(a3 * math.sin(th3), a2 + a3 * math.cos(th3))
    th4 = th234 - th2 - th3
    return [_wrap(th1), _wrap(th2), th3, _wrap(th4), th5, _wrap(th6)], ""


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


_BRANCHES = [(s, w, e) for s in (1, -1) for w in (1, -1) for e in (1, -1)]


def inverse_all(t_base_flange: np.ndarray) -> list[np.ndarray]:
    """All closed-form solutions (up to 8), each wrapped to (-pi, pi]. Raises PlanningError if none."""
    t06 = np.asarray(t_base_flange, dtype=float)
    solutions, reasons = [], []
    for shoulder, wrist, elbow in _BRANCHES:
        q, why = _branch(t06, shoulder, wrist, elbow)
        if q is None:
            reasons.append(why)
        else:
            solutions.append(np.array(q))
    if not solutions:
        if "shoulder" in reasons:
            r = float(np.hypot(*(t06[:2, 3] - DH_D[5] * t06[:2, 2])))
            raise PlanningError(
                f"pose is at the shoulder singularity (wrist centre {r * 1000:.1f} mm from the base axis, "
                f"needs more than {DH_D[3] * 1000:.1f} mm): move the target away from the base axis"
            )
        raise _no_solution(t06, reasons[0])
    return solutions


def _no_solution(t06: np.ndarray, why: str) -> PlanningError:
    return PlanningError(
        f"no inverse kinematics for the flange at {np.round(t06[:3, 3], 4).tolist()} m: {why}; "
        "choose a target inside the UR5e's reach (0.85 m) away from singularities"
    )


def _nearest_equivalents(qs: np.ndarray, q_near: np.ndarray) -> np.ndarray:
    """Shift each joint of each solution by multiples of 2*pi to sit nearest q_near, within the limits."""
    out = q_near + np.arctan2(np.sin(qs - q_near), np.cos(qs - q_near))
    lo, hi = JOINT_LIMITS_RAD[:, 0], JOINT_LIMITS_RAD[:, 1]
    out = np.where(out > hi, out - 2 * np.pi, out)
    return np.where(out < lo, out + 2 * np.pi, out)


def _same_branch(t06: np.ndarray, q_near: np.ndarray) -> np.ndarray | None:
    """The solution on q_near's own branch, if it is regular and within the joint limits (the common case:
    a streamed setpoint a few mm from the current one)."""
    best = None
    for shoulder in (1, -1):  # joint 1's two candidates: keep the one nearer the current joint 1
        q, _ = _branch(t06, shoulder, 1 if _wrap(q_near[4]) >= 0 else -1, 1 if _wrap(q_near[2]) >= 0 else -1)
        if q is not None and (best is None or abs(_wrap(q[0] - q_near[0])) < abs(_wrap(best[0] - q_near[0]))):
            best = q
    if best is None:
        return None
    cand = _nearest_equivalents(np.array(best)[None, :], q_near)[0]
    inside = np.all((cand >= JOINT_LIMITS_RAD[:, 0]) & (cand <= JOINT_LIMITS_RAD[:, 1]))
    return cand if inside and float(np.max(np.abs(cand - q_near))) < FAST_PATH_MAX_RAD else None


def inverse(t_base_flange: np.ndarray, q_near: np.ndarray, max_jump_rad: float | None = None) -> np.ndarray:
    """The solution nearest ``q_near`` (the current branch).

    With ``max_jump_rad`` a solution whose largest joint change exceeds it is refused: near a
    singularity the nearest branch can still be far away, and the arm must not whip around.
    """
    q_near = np.asarray(q_near, dtype=float)
    fast = _same_branch(np.asarray(t_base_flange, dtype=float), q_near)
    if fast is not None and (max_jump_rad is None or float(np.max(np.abs(fast - q_near))) <= max_jump_rad):
        return fast
    cands = _nearest_equivalents(np.array(inverse_all(t_base_flange)), q_near)
    within = np.all((cands >= JOINT_LIMITS_RAD[:, 0]) & (cands <= JOINT_LIMITS_RAD[:, 1]), axis=1)
    if not np.any(within):
        raise PlanningError(
            "every inverse kinematics solution violates the joint limits: choose another target"
        )
    cands = cands[within]
    costs = np.max(np.abs(cands - q_near), axis=1)
    best_i = int(np.argmin(costs))
    best, best_cost = cands[best_i], float(costs[best_i])
    if max_jump_rad is not None and best_cost > max_jump_rad:
        raise PlanningError(
            f"the nearest inverse kinematics solution needs a {np.degrees(best_cost):.1f} deg joint jump "
            f"(limit {np.degrees(max_jump_rad):.1f} deg): the path passes near a singularity or a branch "
            f"change; plan the move through an intermediate pose"
        )
    return best
