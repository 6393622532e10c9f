"""The safety filter (box, height floor, step limits) and the SafeArm gate."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app.config.schema import SafetyConfig
from app.control.motion.safety import SafeArm, SafetyFilter
from app.errors import ConfigError, HardwareError, SafetyError
from app.geometry import matrix_to_rotvec, rotation_angle_between, rotvec_to_matrix
from app.hw.contracts import ArmState

TOOL_DOWN = np.array([np.pi, 0.0, 0.0])
HOME = np.concatenate([[-0.45, -0.1, 0.3], TOOL_DOWN])


class RecordingArm:
    """In-test stand-in for an Arm: records every setpoint and reports the last one as its TCP pose.

    Only the gate logic is under test here; the twin test checks a real arm model.
    """

    def __init__(self, pose=HOME, period_s: float = 0.002, **state_flags) -> None:
        self.period_s = period_s
        self.pose = np.array(pose, dtype=float)
        self.sent: list[np.ndarray] = []
        self.stops = 0
        self.time_s = 0.0
        self.state_flags = dict(state_flags)

    def read_state(self) -> ArmState:
        return ArmState(self.time_s, self.pose, np.zeros(6), **self.state_flags)

    def servo_tcp(self, tcp_pose_in_base) -> None:
        self.sent.append(np.array(tcp_pose_in_base, dtype=float))
        self.pose = self.sent[-1]

    def wait_period(self) -> None:
        self.time_s += self.period_s

    def stop(self) -> None:
        self.stops += 1

    def set_free_drive(self, enabled: bool) -> None:
        pass

    def close(self) -> None:
        pass


def make_filter(**overrides) -> SafetyFilter:
    return SafetyFilter(dataclasses.replace(SafetyConfig(), **overrides))


def with_position(xyz) -> np.ndarray:
    return np.concatenate([xyz, TOOL_DOWN])


def test_a_command_inside_the_limits_passes_unchanged():
    target = HOME + np.array([0.001, -0.001, 0.001, 0, 0, 0])
    decision = make_filter().check(target, HOME)
    assert decision.action == "pass"
    assert decision.reason == ""
    np.testing.assert_allclose(decision.pose_to_send, target)


def test_outside_the_box_is_refused_with_the_axis_and_the_bounds_named():
    last = with_position([0.799, 0.0, 0.3])
    decision = make_filter(on_violation="refuse").check(with_position([0.801, 0.0, 0.3]), last)
    assert decision.action == "refuse"
    assert decision.pose_to_send is None
    assert "TCP x = 0.8010 m is outside the workspace box [-0.8000, 0.8000]" in decision.reason
    assert decision.violations == ("workspace",)


def test_outside_the_box_is_clamped_onto_the_box_face():
    last = with_position([0.799, 0.2, 0.3])
    decision = make_filter(on_violation="clamp").check(with_position([0.802, 0.2, 0.3]), last)
    assert decision.action == "clamp"
    np.testing.assert_allclose(decision.pose_to_send, with_position([0.8, 0.2, 0.3]), atol=1e-12)
    assert "workspace" in decision.reason


def test_below_the_height_floor_is_refused_or_clamped_to_the_floor():
    cfg = dict(min_tcp_height_m=0.05)
    last = with_position([0.3, 0.0, 0.051])
    target = with_position([0.3, 0.0, 0.049])
    refused = make_filter(on_violation="refuse", **cfg).check(target, last)
    assert refused.action == "refuse"
    assert "below the height floor 0.0500 m (safety.min_tcp_height_m)" in refused.reason
    clamped = make_filter(on_violation="refuse", **cfg).check(target, last, on_violation="clamp")
    assert clamped.action == "clamp"
    np.testing.assert_allclose(clamped.pose_to_send[:3], [0.3, 0.0, 0.05], atol=1e-12)


def test_a_large_translation_jump_is_clamped_to_the_step_limit_along_its_direction():
    direction = np.array([3.0, 4.0, 0.0]) / 5.0
    target = HOME.copy()
    target[:3] += 0.05 * direction
    decision = make_filter(on_violation="clamp", max_step_m=0.003).check(target, HOME)
    assert decision.action == "clamp"
    assert decision.violations == ("step_m",)
    np.testing.assert_allclose(decision.pose_to_send[:3], HOME[:3] + 0.003 * direction, atol=1e-12)
    assert "50.00 mm step from the last setpoint exceeds 3.00 mm" in decision.reason


def test_a_large_jump_is_refused_in_refuse_mode():
    target = HOME + np.array([0.0, 0.0, 0.01, 0, 0, 0])
    decision = make_filter(on_violation="refuse", max_step_m=0.003).check(target, HOME)
    assert decision.action == "refuse"
    assert "safety.max_step_m" in decision.reason


def test_a_large_rotation_jump_is_clamped_along_the_geodesic():
    r_last = rotvec_to_matrix(HOME[3:])
    r_target = r_last @ rotvec_to_matrix([0.0, 0.06, 0.08])  # 0.1 rad about a tilted tool axis
    target = np.concatenate([HOME[:3], matrix_to_rotvec(r_target)])
    decision = make_filter(on_violation="clamp", max_step_rad=0.01).check(target, HOME)
    assert decision.violations == ("step_rad",)
    r_sent = rotvec_to_matrix(decision.pose_to_send[3:])
    assert rotation_angle_between(r_last, r_sent) == pytest.approx(0.01, abs=1e-9)
    assert rotation_angle_between(r_sent, r_target) == pytest.approx(0.09, abs=1e-9)


def test_a_non_finite_command_is_refused_even_in_clamp_mode():
    target = HOME.copy()
    target[1] = np.nan
    decision = make_filter(on_violation="clamp").check(target, HOME)
    assert decision.action == "refuse"
    assert "NaN" in decision.reason


def test_an_empty_workspace_box_is_a_config_error():
    with pytest.raises(ConfigError, match="workspace_min_m"):
        make_filter(workspace_min_m=(0.0, 0.0, 0.5), workspace_max_m=(0.5, 0.5, 0.5))


def test_safe_arm_sends_what_the_filter_allows_and_counts_clamps():
    arm = RecordingArm()
    gate = SafeArm(arm, make_filter(on_violation="clamp", max_step_m=0.003))
    inside = HOME + np.array([0.001, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(gate.servo(inside), inside)
    gate.wait_period()
    sent = gate.servo(inside + np.array([0.01, 0, 0, 0, 0, 0]))
    np.testing.assert_allclose(sent[:3], inside[:3] + np.array([0.003, 0, 0]), atol=1e-12)
    np.testing.assert_allclose(arm.sent[-1], sent)
    np.testing.assert_allclose(gate.last_sent_pose, sent)
    assert (gate.sent_count, gate.clamp_count, gate.refusal_count) == (2, 1, 0)


def test_safe_arm_measures_the_first_step_from_the_measured_pose_and_again_after_stop():
    arm = RecordingArm()
    gate = SafeArm(arm, make_filter(on_violation="refuse", max_step_m=0.003))
    with pytest.raises(SafetyError, match="step"):
        gate.servo(HOME + np.array([0.0, 0.0, 0.01, 0, 0, 0]))
    gate.servo(HOME + np.array([0.0, 0.0, 0.002, 0, 0, 0]))
    gate.stop()
    arm.pose = HOME + np.array([0.0, 0.0, 0.1, 0, 0, 0])  # moved by hand while stopped
    np.testing.assert_allclose(gate.stream_start_pose(), arm.pose)
    gate.wait_period()
    np.testing.assert_allclose(gate.servo(arm.pose), arm.pose)


def test_safe_arm_refusal_raises_with_the_reason_and_sends_nothing():
    arm = RecordingArm(pose=with_position([0.3, 0.0, 0.011]))
    gate = SafeArm(arm, make_filter(on_violation="refuse", min_tcp_height_m=0.01))
    with pytest.raises(
        SafetyError, match=r"command refused by the safety filter: TCP z = 0\.0090 m is below"
    ):
        gate.servo(with_position([0.3, 0.0, 0.009]))
    assert arm.sent == []
    assert gate.refusal_count == 1
    assert gate.last_decision.action == "refuse"


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        ({"safety_status": "PROTECTIVE_STOP"}, "safety status is PROTECTIVE_STOP"),
        ({"connected": False}, "connection to the arm is lost"),
        ({"program_running": False}, "control program is not running"),
        ({"robot_mode": "IDLE"}, "robot mode is IDLE"),
    ],
)
def test_safe_arm_stops_and_names_why_when_the_arm_does_not_allow_motion(flags, expected):
    arm = RecordingArm(**flags)
    gate = SafeArm(arm, make_filter())
    with pytest.raises(HardwareError, match=expected):
        gate.servo(HOME)
    assert arm.sent == []
    assert arm.stops == 1


def test_the_state_is_read_once_per_control_cycle_however_long_it_lasts():
    import time

    arm = RecordingArm()
    reads = []
    read = arm.read_state
    arm.read_state = lambda: (reads.append(1), read())[1]
    gate = SafeArm(arm, make_filter())
    first = gate.cycle_state()
    time.sleep(0.03)  # a slow cycle: longer than any wall-time reuse window would allow
    assert gate.cycle_state() is first and len(reads) == 1
    gate.wait_period()  # the cycle ends: the next use reads the arm again
    assert gate.cycle_state() is not first and len(reads) == 2
    gate.stop()  # stopping changes what the arm reports
    gate.cycle_state()
    assert len(reads) == 3
