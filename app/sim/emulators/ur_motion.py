"""Motion the emulated controller executes: each motion turns the previous joint target into the next one,
one controller period at a time, so any backend (exact kinematic tracking or the MuJoCo twin) can follow.

These are approximations of what the UR controller does, good enough for a client to see the right
shape: trapezoidal speed profiles for moveJ/moveL, a first-order servo tracker for servoJ/servoL,
constant-deceleration stops.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from app.geometry import matrix_to_quat, quat_to_matrix, rotvec_to_matrix
from app.kinematics import ur5e

log = logging.getLogger(__name__)

JOINT_SPEED_LIMIT_RADPS = 3.14  # UR5e joints 0-5 (the wrist joints are faster; one limit is enough here)


def trapezoid_duration(distance: float, speed: float, accel: float) -> float:
    """Time to cover ``distance`` from rest to rest with speed and acceleration caps."""
    if distance <= 0.0:
        return 0.0
    if distance < speed * speed / accel:  # never reaches cruise speed: a triangle
        return 2.0 * math.sqrt(distance / accel)
    return distance / speed + speed / accel


def trapezoid_fraction(t: float, distance: float, speed: float, accel: float) -> float:
    """Fraction of ``distance`` covered at time ``t`` on the profile of :func:`trapezoid_duration`."""
    total = trapezoid_duration(distance, speed, accel)
    if distance <= 0.0 or t >= total:
        return 1.0
    if t <= 0.0:
        return 0.0
    peak = min(speed, math.sqrt(distance * accel))
    t_acc = peak / accel
    if t < t_acc:
        s = 0.5 * accel * t * t
    elif t < total - t_acc:
        s = 0.5 * accel * t_acc * t_acc + peak * (t - t_acc)
    else:
        s = distance - 0.5 * accel * (total - t) ** 2
    return min(1.0, max(0.0, s / distance))


def slerp_matrix(rot_a: np.ndarray, rot_b: np.ndarray, s: float) -> np.ndarray:
    qa, qb = matrix_to_quat(rot_a), matrix_to_quat(rot_b)
    dot = float(np.dot(qa, qb))
    if dot < 0.0:
        qb, dot = -qb, -dot
    if dot > 0.9995:
        q = qa + s * (qb - qa)
    else:
        theta = math.acos(dot)
        q = (math.sin((1 - s) * theta) * qa + math.sin(s * theta) * qb) / math.sin(theta)
    return quat_to_matrix(q / np.linalg.norm(q))


class Motion:
    """One active motion. ``advance`` returns the next joint target; ``finished`` once it has arrived."""

    finished = False
    name = "motion"

    def advance(self, q_target: np.ndarray, qd_target: np.ndarray, dt: float) -> np.ndarray:
        raise NotImplementedError


class Hold(Motion):
    finished = True
    name = "hold"

    def advance(self, q_target: np.ndarray, qd_target: np.ndarray, dt: float) -> np.ndarray:
        return q_target


class JointMove(Motion):
    """moveJ: all joints start and stop together; the joint that moves furthest sets the profile."""

    name = "moveJ"

    def __init__(self, q_start: np.ndarray, q_goal: np.ndarray, speed_radps: float, accel_radps2: float):
        self.q_start = np.array(q_start, dtype=float)
        self.delta = np.array(q_goal, dtype=float) - self.q_start
        self.distance = float(np.max(np.abs(self.delta)))
        self.speed, self.accel = max(speed_radps, 1e-6), max(accel_radps2, 1e-6)
        self.duration_s = trapezoid_duration(self.distance, self.speed, self.accel)
        self.t = 0.0

    def advance(self, q_target: np.ndarray, qd_target: np.ndarray, dt: float) -> np.ndarray:
        self.t += dt
        s = trapezoid_fraction(self.t, self.distance, self.speed, self.accel)
        self.finished = self.t >= self.duration_s
        return self.q_start + s * self.delta


class LinearMove(Motion):
    """moveL: the TCP follows a straight line (and a slerp in orientation), IK nearest the last target.

    The translation uses ``speed``/``accel`` in m/s and m/s^2; a move that is mostly rotation uses the same
    numbers in rad/s and rad/s^2 (the longer of the two profiles wins, as both finish together).
    """

    name = "moveL"

    def __init__(
        self,
        t_base_tcp_start: np.ndarray,
        t_base_tcp_goal: np.ndarray,
        t_flange_tcp: np.ndarray,
        speed_mps: float,
        accel_mps2: float,
    ):
        self.start, self.goal = np.array(t_base_tcp_start), np.array(t_base_tcp_goal)
        self.t_tcp_flange = np.linalg.inv(t_flange_tcp)
        length = float(np.linalg.norm(self.goal[:3, 3] - self.start[:3, 3]))
        rot = self.start[:3, :3].T @ self.goal[:3, :3]
        angle = float(np.arccos(np.clip((np.trace(rot) - 1.0) / 2.0, -1.0, 1.0)))
        self.speed, self.accel = max(speed_mps, 1e-6), max(accel_mps2, 1e-6)
        by_length = trapezoid_duration(length, self.speed, self.accel)
        by_angle = trapezoid_duration(angle, self.speed, self.accel)
        self.distance = length if by_length >= by_angle else angle
        self.duration_s = max(by_length, by_angle)
        self.t = 0.0

    def pose_at(self, s: float) -> np.ndarray:
        t = np.eye(4)
        t[:3, 3] = self.start[:3, 3] + s * (self.goal[:3, 3] - self.start[:3, 3])
        t[:3, :3] = slerp_matrix(self.start[:3, :3], self.goal[:3, :3], s)
        return t

    def advance(self, q_target: np.ndarray, qd_target: np.ndarray, dt: float) -> np.ndarray:
        self.t += dt
        s = trapezoid_fraction(self.t, self.distance, self.speed, self.accel)
        self.finished = self.t >= self.duration_s
        # PlanningError propagates: the controller turns it into a protective stop, as a UR does
        return ur5e.inverse(self.pose_at(s) @ self.t_tcp_flange, q_target, max_jump_rad=0.2)


class ServoTracker(Motion):
    """servoJ/servoL: approach the latest setpoint as a first-order lag.

    The time constant grows with the lookahead time and shrinks with the gain (``lookahead * 300 / gain``,
    so the profile default of 0.1 s and gain 300 gives 0.1 s); joint speed is capped. This is not UR's
    filter, but it lags, smooths and settles the way a client expects.
    """

    name = "servo"

    def __init__(self, q_setpoint: np.ndarray, lookahead_s: float, gain: float):
        self.q_setpoint = np.array(q_setpoint, dtype=float)
        self.set_params(lookahead_s, gain)

    def set_params(self, lookahead_s: float, gain: float) -> None:
        lookahead = min(max(lookahead_s, 0.03), 0.2)
        self.tau_s = lookahead * 300.0 / min(max(gain, 100.0), 2000.0)

    def advance(self, q_target: np.ndarray, qd_target: np.ndarray, dt: float) -> np.ndarray:
        alpha = 1.0 - math.exp(-dt / self.tau_s)
        step = (self.q_setpoint - q_target) * alpha
        step = np.clip(step, -JOINT_SPEED_LIMIT_RADPS * dt, JOINT_SPEED_LIMIT_RADPS * dt)
        return q_target + step


class SpeedJoint(Motion):
    """speedJ: ramp the joint speeds to the commanded ones with the given acceleration."""

    name = "speedJ"

    def __init__(self, qd_goal: np.ndarray, accel_radps2: float):
        self.qd_goal = np.array(qd_goal, dtype=float)
        self.accel = max(accel_radps2, 1e-6)

    def advance(self, q_target: np.ndarray, qd_target: np.ndarray, dt: float) -> np.ndarray:
        qd = qd_target + np.clip(self.qd_goal - qd_target, -self.accel * dt, self.accel * dt)
        return q_target + np.clip(qd, -JOINT_SPEED_LIMIT_RADPS, JOINT_SPEED_LIMIT_RADPS) * dt


class SpeedLinear(Motion):
    """speedL: integrate the tool speed (base frame: m/s and rad/s) into a TCP pose and follow it by IK."""

    name = "speedL"

    def __init__(self, xd_goal: np.ndarray, accel_mps2: float, t_flange_tcp: np.ndarray, q_now: np.ndarray):
        self.xd_goal = np.array(xd_goal, dtype=float)
        self.accel = max(accel_mps2, 1e-6)
        self.t_flange_tcp = t_flange_tcp
        self.xd = np.zeros(6)
        self.t_base_tcp = ur5e.forward(q_now) @ t_flange_tcp

    def advance(self, q_target: np.ndarray, qd_target: np.ndarray, dt: float) -> np.ndarray:
        self.xd = self.xd + np.clip(self.xd_goal - self.xd, -self.accel * dt, self.accel * dt)
        self.t_base_tcp[:3, :3] = rotvec_to_matrix(self.xd[3:] * dt) @ self.t_base_tcp[:3, :3]
        self.t_base_tcp[:3, 3] += self.xd[:3] * dt
        t_flange = self.t_base_tcp @ np.linalg.inv(self.t_flange_tcp)
        return ur5e.inverse(t_flange, q_target, max_jump_rad=0.2)


class Stop(Motion):
    """stopJ/stopL/servoStop/speedStop: bring the joint speeds to zero with a constant deceleration."""

    name = "stop"

    def __init__(self, decel_radps2: float):
        self.decel = max(decel_radps2, 1e-3)

    def advance(self, q_target: np.ndarray, qd_target: np.ndarray, dt: float) -> np.ndarray:
        speed = float(np.max(np.abs(qd_target)))
        if speed < 1e-9:
            self.finished = True
            return q_target
        new_speed = max(0.0, speed - self.decel * dt)
        self.finished = new_speed == 0.0
        return q_target + qd_target * (new_speed / speed) * dt
