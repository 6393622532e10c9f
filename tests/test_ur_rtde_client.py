"""The unmodified ur_rtde 1.6.5 client against the UR emulator: the register command protocol.

One receive + control pair serves the module (each ur_rtde object costs 0.5-1 s to tear down).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import rtde_control
import rtde_receive
from ur_fixtures import dashboard_command, emulator_lifetime, start_emulator, wait_gone

from app.config.schema import ArmConfig
from app.geometry import matrix_to_pose, pose_to_matrix
from app.kinematics import ur5e

pytestmark = pytest.mark.timeout(120)
_FLAGS = rtde_control.RTDEControlInterface


@pytest.fixture(scope="module")
def ur_emulator():
    yield from emulator_lifetime()


def _eventually(predicate, timeout_s: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


@pytest.fixture(scope="module")
def client(ur_emulator):
    receive = rtde_receive.RTDEReceiveInterface(ur_emulator.host)
    control = rtde_control.RTDEControlInterface(ur_emulator.host)
    yield receive, control
    control.stopScript()
    del control, receive  # the destructors disconnect


def test_default_receive_recipe_streams_the_robot_state(client):
    receive, control = client
    assert control.isProgramRunning()
    assert _eventually(lambda: receive.getRuntimeState() == 2)  # the receive stream trails by a package
    assert receive.getRobotMode() == 7 and receive.getSafetyMode() == 1
    q = np.array(receive.getActualQ())
    np.testing.assert_allclose(q, ArmConfig().home_joints_rad, atol=1e-9)
    t_flange_tcp = pose_to_matrix(np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0]))
    expected = matrix_to_pose(ur5e.forward(q) @ t_flange_tcp)
    np.testing.assert_allclose(receive.getActualTCPPose(), expected, atol=1e-9)
    assert len(receive.getFtRawWrench()) == 6 and receive.getPayload() == 0.0


def test_move_j_and_ik_agree_with_our_kinematics(client):
    receive, control = client
    goal_q = np.array(receive.getActualQ()) + np.array([0.1, -0.05, 0.05, 0.0, 0.05, -0.1])
    assert control.moveJ(goal_q.tolist(), 1.05, 1.4)
    assert _eventually(lambda: np.allclose(receive.getActualQ(), goal_q, atol=1e-9))
    assert control.isSteady()
    pose = np.array(receive.getActualTCPPose())
    np.testing.assert_allclose(control.getForwardKinematics(), pose, atol=1e-9)
    target = pose.copy()
    target[1] += 0.04
    q_ik = np.array(control.getInverseKinematics(target.tolist()))
    t_flange_tcp = pose_to_matrix(np.array(control.getTCPOffset()))
    np.testing.assert_allclose(matrix_to_pose(ur5e.forward(q_ik) @ t_flange_tcp), target, atol=1e-9)
    assert np.max(np.abs(q_ik - goal_q)) < 0.3  # the branch nearest the current joints


def test_set_tcp_changes_the_reported_tcp(client):
    receive, control = client

    def reports_tcp(offset_z_m: float) -> bool:
        t_base_flange = ur5e.forward(np.array(receive.getActualQ()))
        expected = matrix_to_pose(t_base_flange @ pose_to_matrix(np.array([0, 0, offset_z_m, 0, 0, 0.0])))
        return np.allclose(receive.getActualTCPPose(), expected, atol=1e-9)

    assert control.setTcp([0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
    try:
        assert control.getTCPOffset() == pytest.approx([0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
        assert _eventually(lambda: reports_tcp(0.1))  # the receive stream shows it a cycle later
    finally:
        assert control.setTcp([0.0, 0.0, 0.2, 0.0, 0.0, 0.0])
        assert _eventually(lambda: reports_tcp(0.2))


def test_async_move_l_reports_progress_and_stop_l_halts_it(client):
    receive, control = client
    start = np.array(receive.getActualTCPPose())
    target = start.copy()
    target[2] += 0.2
    before = control.getAsyncOperationProgressEx().operationId()
    assert control.moveL(target.tolist(), 0.1, 0.5, True)
    status = control.getAsyncOperationProgressEx()
    assert status.isAsyncOperationRunning() and status.operationId() == (before + 1) % 128
    control.stopL(2.0)
    pose = np.array(receive.getActualTCPPose())
    assert 0.0 < pose[2] - start[2] < 0.19  # stopped on the way
    assert not control.getAsyncOperationProgressEx().isAsyncOperationRunning()


def test_servo_j_and_speed_j_streams_then_stops(client):
    receive, control = client
    q0 = np.array(receive.getActualQ())
    goal = q0 + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.05])
    for _ in range(250):
        t_cycle = control.initPeriod()
        assert control.servoJ(goal.tolist(), 0.0, 0.0, 0.002, 0.1, 300)
        control.waitPeriod(t_cycle)
    assert control.servoStop(4.0)
    assert _eventually(lambda: np.allclose(receive.getActualQ(), goal, atol=1e-3))  # settled near it
    for _ in range(100):
        t_cycle = control.initPeriod()
        assert control.speedJ([0.0, 0.0, 0.0, 0.0, 0.0, -0.2], 2.0, 0.002)
        control.waitPeriod(t_cycle)
    assert control.speedStop(4.0)
    assert _eventually(lambda: max(abs(v) for v in receive.getActualQd()) < 1e-9)
    assert receive.getActualQ()[5] < goal[5] - 0.01  # it turned back


def test_protective_stop_refuses_commands_until_unlocked_and_reuploaded(client, ur_emulator):
    receive, control = client
    control.triggerProtectiveStop()  # returns False: the stop ends the program before it can answer DONE
    assert _eventually(lambda: receive.isProtectiveStopped() and receive.getSafetyMode() == 3)
    assert not control.isProgramRunning()
    assert not control.moveJ(receive.getActualQ(), 1.0, 1.0)  # refused at once, no hang
    assert dashboard_command(ur_emulator.host, "unlock protective stop") == "Protective stop releasing"
    assert _eventually(lambda: not receive.isProtectiveStopped())  # the stream shows it a cycle later
    assert control.reuploadScript()  # returns at once; the program starts a moment later
    assert _eventually(control.isProgramRunning) and control.moveJ(receive.getActualQ(), 1.0, 1.0)


def test_stop_script_ends_the_program(client):
    receive, control = client
    control.stopScript()  # returns once the runtime state left PLAYING
    assert not control.isProgramRunning() and _eventually(lambda: receive.getRuntimeState() == 1)
    assert not control.isSteady()  # refused: no program
    assert control.reuploadScript() and _eventually(control.isProgramRunning)


def test_a_second_control_interface_finds_the_registers_in_use(client, ur_emulator):
    with pytest.raises(RuntimeError, match="already in use"):
        rtde_control.RTDEControlInterface(ur_emulator.host)


def _move_l_5cm_upper_range(host: str) -> float:
    """Connect with FLAG_UPPER_RANGE_REGISTERS, moveL 5 cm down; the arrival error in m."""
    receive = rtde_receive.RTDEReceiveInterface(host, -1.0, [], False, True)
    control = rtde_control.RTDEControlInterface(
        host, -1.0, _FLAGS.FLAG_UPLOAD_SCRIPT | _FLAGS.FLAG_UPPER_RANGE_REGISTERS
    )
    target = np.array(receive.getActualTCPPose())
    target[2] -= 0.05
    assert control.moveL(target.tolist(), 0.25, 1.2)

    def error_m() -> float:
        return float(np.linalg.norm(np.array(receive.getActualTCPPose())[:3] - target[:3]))

    _eventually(lambda: error_m() < 0.5e-3)
    control.stopScript()
    return error_m()  # both interfaces disconnect when this frame ends


def test_upper_range_registers_and_the_twin_backend():
    """FLAG_UPPER_RANGE_REGISTERS moves every register by 24; the twin arm follows a moveL."""
    emulator = start_emulator(backend="twin")
    pid = emulator.pid
    try:
        assert _move_l_5cm_upper_range(emulator.host) < 0.5e-3
    finally:
        emulator.close()
    assert wait_gone(pid)
