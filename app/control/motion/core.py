"""Pure Cartesian trajectory generation with Ruckig (no arm): coordinates, limits, one OTG wrapper.

Coordinates. Ruckig works on 6 numbers per pose: the TCP position (m, base frame) and a rotation-vector
*offset* ``w`` (rad) from a fixed reference orientation ``R_ref`` (the orientation where the motion
started), composed in the base frame::

    R(w) = exp([w]x) @ R_ref          w = log(R @ R_ref.T)

Any ``w`` maps back to a valid rotation, and a straight line in ``w`` from 0 is the geodesic (slerp)
from ``R_ref``. The angular speed never exceeds ``|dw/dt|`` (the exp-map Jacobian has singular values
<= 1), so the rotation limits hold for the real rotation; acceleration/jerk are exact for the
point-to-point moves (fixed axis) and close to it for small streamed offsets.

Limits. ``MotionConfig`` limits bound the Euclidean norm of the translational and of the rotational
velocity/acceleration/jerk. Ruckig limits each coordinate separately, so:
- point-to-point (``direction_limits``): each coordinate gets the limit scaled by its share of the
  move and Ruckig's phase synchronisation keeps all six on one straight line with one time profile,
  so the norms reach, and never exceed, the configured limits;
- streaming (``box_limits``): the target may change every cycle, so each coordinate gets limit/sqrt(3);
  the norm can then never exceed the limit (conservative: along one axis only 58 % of it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import (
    ControlInterface,
    InputParameter,
    OutputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
    Trajectory,
)

from app.config.schema import MotionConfig
from app.errors import PlanningError
from app.geometry import matrix_to_rotvec, rotvec_to_matrix

_MIN_SHARE = 1e-9  # a coordinate that barely moves still needs a positive limit
_BOX_SCALE = 1.0 / np.sqrt(3.0)


class RotvecChart:
    """Pose <-> [x, y, z, wx, wy, wz] with w the base-frame rotation-vector offset from ``R_ref``."""

    def __init__(self, reference_pose: np.ndarray) -> None:
        self.reference_rotation = rotvec_to_matrix(np.asarray(reference_pose, dtype=float)[3:6])

    def to_coords(self, tcp_pose_in_base: np.ndarray, near: np.ndarray | None = None) -> np.ndarray:
        """The coordinates of a pose; of the equivalent offsets (w, w -/+ 2*pi*w/|w|) the one nearest
        ``near`` (the current offset), so a streamed orientation never jumps across the +-pi wrap."""
        pose = np.asarray(tcp_pose_in_base, dtype=float)
        w = matrix_to_rotvec(rotvec_to_matrix(pose[3:6]) @ self.reference_rotation.T)
        if near is not None:
            angle = float(np.linalg.norm(w))
            if angle > 1e-9:
                alternative = w * (1.0 - 2.0 * np.pi / angle)
                if np.linalg.norm(alternative - near) < np.linalg.norm(w - near):
                    w = alternative
        return np.concatenate([pose[:3], w])

    def to_pose(self, coords: np.ndarray) -> np.ndarray:
        c = np.asarray(coords, dtype=float)
        rotation = rotvec_to_matrix(c[3:6]) @ self.reference_rotation
        return np.concatenate([c[:3], matrix_to_rotvec(rotation)])


def _limit_vectors(cfg: MotionConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    v = np.array([cfg.max_speed_mps] * 3 + [cfg.max_rot_speed_radps] * 3)
    a = np.array([cfg.max_accel_mps2] * 3 + [cfg.max_rot_accel_radps2] * 3)
    j = np.array([cfg.max_jerk_mps3] * 3 + [cfg.max_rot_jerk_radps3] * 3)
    return v, a, j


def box_limits(cfg: MotionConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-coordinate limits whose vector norm can never exceed the configured norm limits."""
    return tuple(x * _BOX_SCALE for x in _limit_vectors(cfg))


def direction_limits(
    cfg: MotionConfig, delta_coords: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-coordinate limits for a straight move by ``delta_coords`` (phase-synchronised)."""
    d = np.asarray(delta_coords, dtype=float)
    share = np.empty(6)
    for part in (slice(0, 3), slice(3, 6)):
        length = float(np.linalg.norm(d[part]))
        share[part] = np.abs(d[part]) / length if length > 0 else _BOX_SCALE
    share = np.maximum(share, _MIN_SHARE)
    v, a, j = _limit_vectors(cfg)
    return v * share, a * share, j * share


class CartesianOtg:
    """One Ruckig instance over the 6 coordinates; every ``Result`` is checked."""

    def __init__(self, period_s: float, start_pose: np.ndarray) -> None:
        self.period_s = float(period_s)
        self.chart = RotvecChart(start_pose)
        self._otg = Ruckig(6, self.period_s)
        self._inp = InputParameter(6)
        self._out = OutputParameter(6)
        self._inp.current_position = self.chart.to_coords(start_pose).tolist()
        self._inp.current_velocity = [0.0] * 6
        self._inp.current_acceleration = [0.0] * 6
        self.finished = False

    @property
    def position(self) -> np.ndarray:
        return np.array(self._inp.current_position)

    @property
    def velocity(self) -> np.ndarray:
        return np.array(self._inp.current_velocity)

    @property
    def acceleration(self) -> np.ndarray:
        return np.array(self._inp.current_acceleration)

    @property
    def jerk(self) -> np.ndarray:
        return np.array(self._out.new_jerk)

    @property
    def pose(self) -> np.ndarray:
        return self.chart.to_pose(self.position)

    @property
    def duration_s(self) -> float:
        return float(self._out.trajectory.duration)

    def set_limits(self, limits: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        v, a, j = limits
        self._inp.max_velocity = v.tolist()
        self._inp.max_acceleration = a.tolist()
        self._inp.max_jerk = j.tolist()

    def target_position(self, coords: np.ndarray, synchronization: Synchronization) -> None:
        self._inp.control_interface = ControlInterface.Position
        self._inp.synchronization = synchronization
        self._inp.target_position = np.asarray(coords, dtype=float).tolist()
        self._inp.target_velocity = [0.0] * 6
        self._inp.target_acceleration = [0.0] * 6
        self.finished = False

    def target_state(
        self, coords: np.ndarray, velocity: np.ndarray, synchronization: Synchronization
    ) -> None:
        """Reach ``coords`` moving at ``velocity`` (a moving target followed cycle by cycle)."""
        self._inp.control_interface = ControlInterface.Position
        self._inp.synchronization = synchronization
        self._inp.target_position = np.asarray(coords, dtype=float).tolist()
        self._inp.target_velocity = np.asarray(velocity, dtype=float).tolist()
        self._inp.target_acceleration = [0.0] * 6
        self.finished = False

    def target_rest(self) -> None:
        """Brake: velocity and acceleration to zero within the limits, wherever that ends."""
        self._inp.control_interface = ControlInterface.Velocity
        self._inp.synchronization = Synchronization.Phase
        self._inp.target_velocity = [0.0] * 6
        self._inp.target_acceleration = [0.0] * 6
        self.finished = False

    def planned_duration_s(self) -> float:
        """Duration of the trajectory to the current target from the current state (nothing advances)."""
        trajectory = Trajectory(6)
        self._check(self._call(self._otg.calculate, self._inp, trajectory))
        return float(trajectory.duration)

    def update(self) -> bool:
        """Advance one period from the previous output; True once the target state is reached."""
        result = self._call(self._otg.update, self._inp, self._out)
        self._check(result)
        self._out.pass_to_input(self._inp)
        self.finished = result == Result.Finished
        return self.finished

    def _call(self, method, *args) -> Result:
        try:
            return method(*args)
        except RuckigError as exc:
            raise PlanningError(
                f"the trajectory generator rejected the input: {exc}; "
                "check the target and the [motion] limits"
            ) from exc

    def _check(self, result: Result) -> None:
        if result not in (Result.Working, Result.Finished):
            raise PlanningError(
                f"the trajectory generator failed ({result.name}) from {np.round(self.position, 5).tolist()} "
                f"to {np.round(self._inp.target_position, 5).tolist()}: "
                "check the target and the [motion] limits"
            )


def point_to_point(
    start_pose: np.ndarray, goal_pose: np.ndarray, cfg: MotionConfig, period_s: float
) -> CartesianOtg:
    """An OTG set up for a straight, jerk-limited rest-to-rest move (first update not yet run)."""
    start, goal = _finite_pose(start_pose, "start pose"), _finite_pose(goal_pose, "goal pose")
    otg = CartesianOtg(period_s, start)
    goal_coords = otg.chart.to_coords(goal)
    otg.set_limits(direction_limits(cfg, goal_coords - otg.position))
    otg.target_position(goal_coords, Synchronization.Phase)
    return otg


def _finite_pose(values, what: str) -> np.ndarray:
    pose = np.asarray(values, dtype=float).reshape(-1)
    if pose.shape != (6,) or not np.all(np.isfinite(pose)):
        raise PlanningError(f"the {what} must be 6 finite numbers [x, y, z, rx, ry, rz], got {values!r}")
    return pose


@dataclass(frozen=True)
class CartesianSamples:
    """A sampled trajectory: row k is the state after k+1 periods (Ruckig's own outputs)."""

    time_s: np.ndarray  # (N,)
    poses: np.ndarray  # (N, 6) TCP poses in base
    coords: np.ndarray  # (N, 6) [x, y, z, w] (see the module docstring)
    velocity: np.ndarray  # (N, 6) d coords / dt
    acceleration: np.ndarray  # (N, 6)
    jerk: np.ndarray  # (N, 6)
    duration_s: float
    reference_rotation: np.ndarray  # R_ref (3x3)


def sample_cartesian(
    start_pose: np.ndarray, goal_pose: np.ndarray, cfg: MotionConfig, period_s: float | None = None
) -> CartesianSamples:
    """Sample the move ``start_pose -> goal_pose`` at ``period_s`` (default ``cfg.period_s``)."""
    period = cfg.period_s if period_s is None else period_s
    otg = point_to_point(start_pose, goal_pose, cfg, period)
    rows = []
    for _ in range(_max_cycles(cfg, start_pose, goal_pose, period)):
        finished = otg.update()
        rows.append((otg.position, otg.velocity, otg.acceleration, otg.jerk))
        if finished:
            break
    else:
        raise PlanningError(
            "the trajectory did not finish within its cycle budget: check the [motion] limits"
        )
    coords, vel, acc, jerk = (np.array(x) for x in zip(*rows, strict=True))
    return CartesianSamples(
        time_s=period * np.arange(1, len(rows) + 1),
        poses=np.array([otg.chart.to_pose(c) for c in coords]),
        coords=coords,
        velocity=vel,
        acceleration=acc,
        jerk=jerk,
        duration_s=otg.duration_s,
        reference_rotation=otg.chart.reference_rotation,
    )


def plan_cartesian(
    start_pose: np.ndarray, goal_pose: np.ndarray, cfg: MotionConfig, period_s: float | None = None
) -> np.ndarray:
    """The TCP setpoints (N, 6) of the move, one per period; the last one is the goal."""
    return sample_cartesian(start_pose, goal_pose, cfg, period_s).poses


def _max_cycles(cfg: MotionConfig, start_pose, goal_pose, period_s: float) -> int:
    # Generous: the time at the slowest limit twice over, plus the ramp times.
    d_m = float(np.linalg.norm(np.asarray(goal_pose, float)[:3] - np.asarray(start_pose, float)[:3]))
    bound_s = 2 * (d_m / cfg.max_speed_mps + 2 * np.pi / cfg.max_rot_speed_radps)
    bound_s += 4 * (cfg.max_speed_mps / cfg.max_accel_mps2 + cfg.max_accel_mps2 / cfg.max_jerk_mps3)
    bound_s += 4 * (
        cfg.max_rot_speed_radps / cfg.max_rot_accel_radps2
        + cfg.max_rot_accel_radps2 / cfg.max_rot_jerk_radps3
    )
    return int(np.ceil(bound_s / period_s)) + 10
