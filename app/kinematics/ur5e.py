"""UR5e forward and analytic inverse kinematics (standard DH, UR's published parameters).

``forward(q)`` gives the flange pose T_base_flange exactly as the UR controller computes it (no
calibration offsets). ``inverse`` solves the 8 closed-form branches and keeps the one nearest the
current joints, so a path never flips shoulder, elbow or wrist on its own.
"""

from __future__ import annotations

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


def inverse_all(t_base_flange: np.ndarray) -> list[np.ndarray]:
    """All closed-form solutions (up to 8), each wrapped to (-pi, pi]. Raises PlanningError if none."""
    d4, d6 = DH_D[3], DH_D[5]
    a2, a3 = DH_A[1], DH_A[2]
    t06 = np.asarray(t_base_flange, dtype=float)
    p05 = t06 @ np.array([0.0, 0.0, -d6, 1.0])
    r05 = float(np.hypot(p05[0], p05[1]))
    if r05 < d4 + SHOULDER_SINGULAR_M:
        raise PlanningError(
            f"pose is at the shoulder singularity (wrist centre {r05 * 1000:.1f} mm from the base axis, "
            f"needs more than {d4 * 1000:.1f} mm): move the target away from the base's vertical axis"
        )
    phi = np.arctan2(p05[1], p05[0])
    psi = np.arccos(np.clip(d4 / r05, -1.0, 1.0))
    t60 = _inv(t06)
    solutions: list[np.ndarray] = []
    reasons: list[str] = []
    for th1 in (phi + psi + np.pi / 2, phi - psi + np.pi / 2):
        s1, c1 = np.sin(th1), np.cos(th1)
        c5 = (t06[0, 3] * s1 - t06[1, 3] * c1 - d4) / d6
        if abs(c5) > 1.0 + 1e-9:
            reasons.append("wrist out of reach")
            continue
        for th5 in (np.arccos(np.clip(c5, -1, 1)), -np.arccos(np.clip(c5, -1, 1))):
            s5 = np.sin(th5)
            if abs(s5) < WRIST_SINGULAR:
                reasons.append("wrist singularity (joint 5 near 0 or 180 deg)")
                continue
            th6 = np.arctan2((-t60[1, 0] * s1 + t60[1, 1] * c1) / s5, (t60[0, 0] * s1 - t60[0, 1] * c1) / s5)
            t01 = _dh(th1, 0)
            t45 = _dh(th5, 4)
            t56 = _dh(th6, 5)
            t14 = _inv(t01) @ t06 @ _inv(t45 @ t56)
            p13 = t14 @ np.array([0.0, -d4, 0.0, 1.0])
            p13_norm_sq = p13[0] ** 2 + p13[1] ** 2
            c3 = (p13_norm_sq - a2**2 - a3**2) / (2 * a2 * a3)
            if abs(c3) > 1.0 - REACH_MARGIN:
                reasons.append("out of reach (elbow fully stretched)")
                continue
            for th3 in (np.arccos(c3), -np.arccos(c3)):
                p13_norm = np.sqrt(p13_norm_sq)
                th2 = -np.arctan2(p13[1], -p13[0]) + np.arcsin(a3 * np.sin(th3) / p13_norm)
                t12 = _dh(th2, 1)
                t23 = _dh(th3, 2)
                t34 = _inv(t23) @ _inv(t12) @ t14
                th4 = np.arctan2(t34[1, 0], t34[0, 0])
                q = np.array([th1, th2, th3, th4, th5, th6])
                solutions.append(np.arctan2(np.sin(q), np.cos(q)))
    if not solutions:
        why = reasons[0] if reasons else "no solution"
        raise PlanningError(
            f"no inverse kinematics for the flange at {np.round(t06[:3, 3], 4).tolist()} m: "
            f"{why}; choose a target inside the UR5e's reach (0.85 m) away from singularities"
        )
    return solutions


def _nearest_equivalent(q: np.ndarray, q_near: np.ndarray) -> np.ndarray:
    """Shift each joint by multiples of 2*pi to sit nearest q_near, within the joint limits."""
    out = q_near + np.arctan2(np.sin(q - q_near), np.cos(q - q_near))
    for i in range(6):
        lo, hi = JOINT_LIMITS_RAD[i]
        while out[i] > hi:
            out[i] -= 2 * np.pi
        while out[i] < lo:
            out[i] += 2 * np.pi
    return out


def inverse(t_base_flange: np.ndarray, q_near: np.ndarray, max_jump_rad: float | None = None) -> np.ndarray:
    """The solution nearest ``q_near`` (the current branch).

    With ``max_jump_rad`` a solution whose largest joint change exceeds it is refused: near a
    singularity the nearest branch can still be far away, and the arm must not whip around.
    """
    q_near = np.asarray(q_near, dtype=float)
    best, best_cost = None, np.inf
    for q in inverse_all(t_base_flange):
        cand = _nearest_equivalent(q, q_near)
        if not np.all((cand >= JOINT_LIMITS_RAD[:, 0]) & (cand <= JOINT_LIMITS_RAD[:, 1])):
            continue
        cost = float(np.max(np.abs(cand - q_near)))
        if cost < best_cost:
            best, best_cost = cand, cost
    if best is None:
        raise PlanningError(
            "every inverse kinematics solution violates the joint limits: choose another target"
        )
    if max_jump_rad is not None and best_cost > max_jump_rad:
        raise PlanningError(
            f"the nearest inverse kinematics solution needs a {np.degrees(best_cost):.1f} deg joint jump "
            f"(limit {np.degrees(max_jump_rad):.1f} deg): the path passes near a singularity or a branch "
            f"change; plan the move through an intermediate pose"
        )
    return best
