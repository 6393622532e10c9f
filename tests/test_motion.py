"""Ruckig Cartesian motion (pure samples, blocking moves, streaming) and loop timing.

How the limits are checked. Velocity comes from first differences of the sampled setpoints (exactly what
the arm receives). Acceleration comes from first differences of Ruckig's ``new_velocity``, and jerk from
Ruckig's ``new_jerk`` (plus first differences of ``new_acceleration``): third differences of positions
at 2 ms amplify rounding by 1/dt^3 = 1.25e8, so they say more about float noise than about the motion.
By the mean-value theorem a first difference never exceeds the derivative's bound, so 1 % is ample.
"""

from __future__ import annotations

import dataclasses
import itertools
import threading

import numpy as np
import pytest

from app.config.schema import MotionConfig, SafetyConfig
from app.control.motion.cartesian import CartesianMotion, ServoStream, plan_cartesian, sample_cartesian
from app.control.motion.core import RotvecChart
from app.control.motion.loop import LoopTimer
from app.control.motion.safety import SafeArm, SafetyFilter
from app.errors import HardwareError, PlanningError, SafetyError
from app.geometry import matrix_to_rotvec, rotation_angle_between, rotvec_to_matrix
from app.hw.contracts import ArmState

CFG = MotionConfig()
DT = CFG.period_s
TOOL_DOWN = np.array([np.pi, 0.0, 0.0])
HOME = np.concatenate([[-0.45, -0.1, 0.3], TOOL_DOWN])
TOL = 1.01


class RecordingArm:
    """In-test stand-in for an Arm: records setpoints, reports the last one (plus ``offset``) as its TCP.

    ``on_cycle(arm)`` runs in every wait_period (to cancel or fault mid-move). Integration truth comes
    from tests/test_motion_twin.py.
    """

    def __init__(self, pose=HOME, offset=(0, 0, 0, 0, 0, 0), on_cycle=None) -> None:
        self.period_s = DT
        self.pose = np.array(pose, dtype=float)
        self.offset = np.array(offset, dtype=float)
        self.sent: list[np.ndarray] = []
        self.stops = 0
        self.cycles = 0
        self.flags: dict = {}
        self.on_cycle = on_cycle

    def read_state(self) -> ArmState:
        return ArmState(self.cycles * DT, self.pose + self.offset, np.zeros(6), **self.flags)

    def servo_tcp(self, tcp_pose_in_base) -> None:
        self.sent.append(np.array(tcp_pose_in_base, dtype=float))
        self.pose = self.sent[-1]

    def wait_period(self) -> None:
        self.cycles += 1
        if self.on_cycle is not None:
            self.on_cycle(self)

    def stop(self) -> None:
        self.stops += 1

    def set_free_drive(self, enabled: bool) -> None:
        pass

    def close(self) -> None:
        pass


def gate(arm, **safety) -> SafeArm:
    return SafeArm(arm, SafetyFilter(dataclasses.replace(SafetyConfig(), **safety)))


def rotated(pose, rotvec_in_base) -> np.ndarray:
    r = rotvec_to_matrix(rotvec_in_base) @ rotvec_to_matrix(pose[3:])
    return np.concatenate([pose[:3], matrix_to_rotvec(r)])


def norms(x: np.ndarray) -> np.ndarray:
    return np.linalg.norm(x, axis=1)


def angular_speeds(poses: np.ndarray) -> np.ndarray:
    rs = [rotvec_to_matrix(p[3:]) for p in poses]
    return np.array([rotation_angle_between(a, b) / DT for a, b in itertools.pairwise(rs)])


def assert_setpoints_within_limits(poses: np.ndarray, cfg: MotionConfig = CFG) -> None:
    """Finite differences of what the arm receives: speed and angular speed."""
    assert norms(np.diff(poses[:, :3], axis=0) / DT).max() <= cfg.max_speed_mps * TOL
    assert angular_speeds(poses).max() <= cfg.max_rot_speed_radps * TOL


def assert_kinematics_within_limits(vel, acc, jerk, cfg: MotionConfig = CFG) -> None:
    """Ruckig's own outputs (see the module docstring), translation and rotation separately."""
    for part, v, a, j in (
        (slice(0, 3), cfg.max_speed_mps, cfg.max_accel_mps2, cfg.max_jerk_mps3),
        (slice(3, 6), cfg.max_rot_speed_radps, cfg.max_rot_accel_radps2, cfg.max_rot_jerk_radps3),
    ):
        assert norms(vel[:, part]).max() <= v * TOL
        assert norms(acc[:, part]).max() <= a * TOL
        assert norms(np.diff(vel[:, part], axis=0) / DT).max() <= a * TOL
        assert norms(jerk[:, part]).max() <= j * TOL
        assert norms(np.diff(acc[:, part], axis=0) / DT).max() <= j * TOL


MOVES = {
    "translation-bound": (HOME, HOME + np.array([0.30, -0.20, -0.15, 0, 0, 0])),
    "rotation-bound": (HOME, rotated(HOME + np.array([0.02, 0.03, -0.01, 0, 0, 0]), [0.1, 0.2, 0.9])),
    "short": (HOME, HOME + np.array([0.0, 0.0, 0.0005, 0, 0, 0])),
}


@pytest.mark.parametrize("name", sorted(MOVES))
def test_a_move_respects_the_limits_follows_a_straight_line_and_arrives(name):
    start, goal = MOVES[name]
    s = sample_cartesian(start, goal, CFG)
    poses = np.vstack([start, s.poses])
    assert_setpoints_within_limits(poses)
    vel = np.vstack([np.zeros(6), s.velocity])
    acc = np.vstack([np.zeros(6), s.acceleration])
    assert_kinematics_within_limits(vel, acc, s.jerk)
    assert np.linalg.norm(s.poses[-1, :3] - goal[:3]) < 1e-4
    r_goal = rotvec_to_matrix(goal[3:])
    assert rotation_angle_between(rotvec_to_matrix(s.poses[-1, 3:]), r_goal) < 1e-6
    assert norms(s.velocity[-1:]).max() < 1e-9  # at rest at the end
    # One straight line in the 6 coordinates (phase synchronisation): every sample is a multiple of delta.
    delta = RotvecChart(start).to_coords(goal) - RotvecChart(start).to_coords(start)
    along = (s.coords - RotvecChart(start).to_coords(start)) @ delta / (delta @ delta)
    off_line = s.coords - RotvecChart(start).to_coords(start) - np.outer(along, delta)
    assert np.abs(off_line).max() < 1e-9


def test_the_binding_limit_is_reached_so_the_limits_are_not_overly_conservative():
    s = sample_cartesian(*MOVES["translation-bound"], CFG)
    assert norms(s.velocity[:, :3]).max() >= 0.99 * CFG.max_speed_mps
    assert norms(s.acceleration[:, :3]).max() >= 0.99 * CFG.max_accel_mps2
    s = sample_cartesian(*MOVES["rotation-bound"], CFG)
    assert norms(s.velocity[:, 3:]).max() >= 0.99 * CFG.max_rot_speed_radps


def test_plan_cartesian_gives_one_pose_per_period_ending_at_the_goal():
    start, goal = MOVES["translation-bound"]
    poses = plan_cartesian(start, goal, CFG)
    s = sample_cartesian(start, goal, CFG)
    assert poses.shape == (len(s.time_s), 6)
    assert s.duration_s == pytest.approx(len(poses) * DT, abs=DT)
    np.testing.assert_allclose(poses[-1], goal, atol=1e-9)


def test_the_rotation_offset_chart_round_trips_and_keeps_the_branch_nearest_the_current_offset():
    chart = RotvecChart(HOME)
    pose = rotated(HOME + np.array([0.1, 0, 0, 0, 0, 0]), [0.3, -0.2, 0.5])
    np.testing.assert_allclose(chart.to_pose(chart.to_coords(pose)), pose, atol=1e-12)
    nearly_half_turn = rotated(HOME, [0.0, 0.0, np.pi - 0.01])
    past_half_turn = rotated(HOME, [0.0, 0.0, np.pi + 0.01])  # the shortest offset flips sign here
    w_before = chart.to_coords(nearly_half_turn)[3:]
    w_after = chart.to_coords(past_half_turn, near=w_before)[3:]
    np.testing.assert_allclose(w_after, [0.0, 0.0, np.pi + 0.01], atol=1e-9)
    r_expected = rotvec_to_matrix(past_half_turn[3:])
    assert (
        rotation_angle_between(rotvec_to_matrix(chart.to_pose(np.r_[HOME[:3], w_after])[3:]), r_expected)
        < 1e-9
    )


def test_move_to_streams_a_limited_trajectory_through_the_gate_and_arrives():
    arm = RecordingArm()
    goal = rotated(HOME + np.array([0.05, 0.0, 0.0, 0, 0, 0]), [0.0, 0.0, 0.2])
    result = CartesianMotion(gate(arm), CFG).move_to(goal)
    assert result.arrived and not result.cancelled
    assert result.position_error_m < 1e-4
    assert result.rotation_error_rad < 1e-6
    np.testing.assert_allclose(arm.sent[-1], goal, atol=1e-9)
    assert_setpoints_within_limits(np.vstack([HOME, *arm.sent]))
    assert result.loop.cycles == result.cycles
    assert result.loop.overruns == 0
    assert arm.stops == 0  # a completed move holds the goal; the next one continues from it
    again = CartesianMotion(gate(arm), CFG).move_to(goal + np.array([0, 0, 0.01, 0, 0, 0]))
    assert again.arrived


def test_cancel_brakes_to_rest_within_the_limits_and_stops_the_arm():
    cancel = threading.Event()

    def cancel_at_cycle_100(arm):
        if arm.cycles == 100:
            cancel.set()

    arm = RecordingArm(on_cycle=cancel_at_cycle_100)
    goal = HOME + np.array([0.2, 0.0, 0.0, 0, 0, 0])
    result = CartesianMotion(gate(arm), CFG, cancel_event=cancel).move_to(goal)
    assert result.cancelled and not result.arrived
    assert arm.stops == 1
    poses = np.vstack([HOME, *arm.sent])
    assert_setpoints_within_limits(poses)
    speeds = norms(np.diff(poses[:, :3], axis=0) / DT)
    assert speeds[100] > 0.05  # it was moving when cancelled ...
    assert speeds[-1] < 1e-5  # ... and ends at rest (m/s), short of the goal
    accel = norms(np.diff(np.diff(poses[:, :3], axis=0), axis=0)) / DT**2
    assert accel.max() <= CFG.max_accel_mps2 * TOL
    assert result.commanded_pose[0] < goal[0] - 0.01


def test_a_protective_stop_mid_move_raises_and_stops_the_arm():
    def protective_stop_at_cycle_50(arm):
        if arm.cycles == 50:
            arm.flags = {"safety_status": "PROTECTIVE_STOP"}

    arm = RecordingArm(on_cycle=protective_stop_at_cycle_50)
    with pytest.raises(HardwareError, match="PROTECTIVE_STOP"):
        CartesianMotion(gate(arm), CFG).move_to(HOME + np.array([0.1, 0, 0, 0, 0, 0]))
    assert len(arm.sent) == 50
    assert arm.stops >= 1


def test_a_goal_outside_the_workspace_is_refused_on_the_way_and_the_arm_stopped():
    arm = RecordingArm()
    goal = HOME + np.array([0.0, 0.0, -0.295, 0, 0, 0])  # 5 mm above the base plane, floor is 10 mm
    with pytest.raises(SafetyError, match="height floor"):
        CartesianMotion(gate(arm, on_violation="refuse"), CFG).move_to(goal)
    assert arm.sent[-1][2] >= 0.01
    assert arm.stops == 1


def test_move_to_refuses_a_timeout_shorter_than_the_trajectory_before_moving():
    arm = RecordingArm()
    with pytest.raises(PlanningError, match=r"needs \d+\.\d+ s under the \[motion\] limits"):
        CartesianMotion(gate(arm), CFG).move_to(HOME + np.array([0.3, 0, 0, 0, 0, 0]), timeout_s=0.5)
    assert arm.sent == []


def test_an_arm_that_never_settles_raises_instead_of_returning():
    arm = RecordingArm(offset=(0.0, 0.0, -0.001, 0, 0, 0))  # sags 1 mm under the setpoint
    with pytest.raises(HardwareError, match=r"did not arrive: still 1\.000 mm"):
        CartesianMotion(gate(arm), CFG, settle_timeout_s=0.1).move_to(HOME + np.array([0.02, 0, 0, 0, 0, 0]))
    assert arm.stops == 1


def test_a_non_finite_goal_is_a_planning_error():
    with pytest.raises(PlanningError, match="6 finite numbers"):
        CartesianMotion(gate(RecordingArm()), CFG).move_to([0.1, np.nan, 0.3, 0, 0, 0])


def test_a_stream_whose_target_jumps_every_cycle_stays_within_limits_and_stops_at_rest():
    rng = np.random.default_rng(7)
    arm = RecordingArm()
    stream = ServoStream(gate(arm), CFG)
    vel, acc, jerk = [], [], []
    for _ in range(600):
        jump = np.concatenate([rng.uniform(-0.05, 0.05, 3), np.zeros(3)])
        stream.set_target(rotated(HOME + jump, rng.uniform(-0.4, 0.4, 3)))
        stream.step()
        for store, x in zip((vel, acc, jerk), stream.kinematics(), strict=True):
            store.append(x)
    assert norms(np.array(vel)[:, :3]).max() > 0.01  # it did move
    stream.stop()
    assert not stream.active and arm.stops == 1
    poses = np.vstack([HOME, *arm.sent])
    assert_setpoints_within_limits(poses)
    assert_kinematics_within_limits(np.array(vel), np.array(acc), np.array(jerk))
    assert norms(np.diff(poses[-2:, :3], axis=0)).max() / DT < 1e-5  # at rest after stop() (m/s)
    brake = poses[600:]
    assert norms(np.diff(np.diff(brake[:, :3], axis=0), axis=0)).max() / DT**2 <= CFG.max_accel_mps2 * TOL


def test_run_until_reaches_a_fixed_target_and_times_out_with_an_error():
    arm = RecordingArm()
    stream = ServoStream(gate(arm), CFG)
    target = rotated(HOME + np.array([0.01, -0.02, 0.01, 0, 0, 0]), [0.0, 0.0, -0.3])
    stream.set_target(target)
    assert stream.run_until(lambda: stream.at_target, timeout_s=2.0)
    np.testing.assert_allclose(arm.sent[-1][:3], target[:3], atol=1e-9)
    r_sent, r_target = rotvec_to_matrix(arm.sent[-1][3:]), rotvec_to_matrix(target[3:])
    assert rotation_angle_between(r_sent, r_target) < 1e-9
    stream.set_target(HOME + np.array([0.3, 0, 0, 0, 0, 0]))
    with pytest.raises(PlanningError, match=r"did not meet its condition within 0\.10 s"):
        stream.run_until(lambda: stream.at_target, timeout_s=0.1)
    assert arm.stops == 1 and not stream.active


def test_run_until_returns_false_and_brakes_when_cancelled():
    cancel = threading.Event()
    arm = RecordingArm(on_cycle=lambda a: cancel.set() if a.cycles == 30 else None)
    stream = ServoStream(gate(arm), CFG)
    stream.set_target(HOME + np.array([0.2, 0, 0, 0, 0, 0]))
    assert stream.run_until(lambda: False, timeout_s=5.0, cancel_event=cancel) is False
    assert arm.stops == 1
    assert np.linalg.norm(arm.sent[-1][:3] - arm.sent[-2][:3]) / DT < 1e-5  # at rest (m/s)


def test_loop_timer_counts_cycles_overruns_and_period_error():
    timer = LoopTimer(0.002, watchdog_periods=10)
    times = [0.0, 0.002, 0.004, 0.0065, 0.0085, 0.0105]  # one 2.5 ms cycle (25 % over)
    for t in times:
        timer.tick(t)
    stats = timer.stats()
    assert stats.cycles == 5
    assert stats.overruns == 1
    assert stats.max_error_s == pytest.approx(0.0005)
    assert stats.p50_error_s == pytest.approx(0.0, abs=1e-12)
    assert stats.mean_period_s == pytest.approx(0.0105 / 5)


def test_loop_timer_watchdog_raises_a_hardware_error():
    timer = LoopTimer(0.002, watchdog_periods=10)
    timer.start(0.0)
    timer.tick(0.002)
    with pytest.raises(HardwareError, match=r"a cycle took 30\.0 ms, more than 10 periods"):
        timer.tick(0.032)
    with pytest.raises(HardwareError, match="watchdog"):
        timer.check_watchdog(0.1)
