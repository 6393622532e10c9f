"""The UR emulator's parts without sockets: script parsing, motion profiles, the controller's safety rules."""

from __future__ import annotations

import time

import numpy as np
import pytest

from app.config.schema import ArmConfig
from app.geometry import pose_to_matrix
from app.kinematics import ur5e
from app.sim.emulators.ur_backend import KinematicBackend
from app.sim.emulators.ur_control_script import READY, ControlScript
from app.sim.emulators.ur_controller import SAFETY_PROTECTIVE, URController
from app.sim.emulators.ur_motion import LinearMove, ServoTracker, trapezoid_duration, trapezoid_fraction
from app.sim.emulators.ur_script_port import ProgramAssembler, RegisterWriterProgram, build_program

HOME = np.array(ArmConfig().home_joints_rad)
TCP = [0.0, 0.0, 0.2, 0.0, 0.0, 0.0]


def test_programs_are_cut_at_the_top_level_end_and_offsets_read_across_the_newline():
    text = (
        b"def rtde_control():\n"
        b"    global reg_offset_float = # float register offset\n"
        b"24    global reg_offset_int = # int register offset\n"
        b"24    def inner():\n        textmsg(1)\n    end\n"
        b"end\n"
        b"set_digital_out(1, True)\n"
        b"def myfn():\n\twrite_output_integer_register(0 +24, 1)\n"
        b"\twrite_output_integer_register(24, 2)\nend\n"
    )
    assembler = ProgramAssembler()
    scripts = assembler.feed(text[:70]) + assembler.feed(text[70:])  # split mid-line, as TCP may
    assert [(s.kind, s.name) for s in scripts] == [
        ("def", "rtde_control"),
        ("line", "set_digital_out"),
        ("def", "myfn"),
    ]
    control = build_program(scripts[0])
    assert isinstance(control, ControlScript) and (control.oi, control.od) == (24, 24)
    custom = build_program(scripts[2])
    assert isinstance(custom, RegisterWriterProgram) and custom.writes == [(24, 1), (24, 2)]


def test_trapezoid_profile_reaches_the_distance_at_the_duration():
    total = trapezoid_duration(0.1, 0.25, 1.2)
    assert total == pytest.approx(0.1 / 0.25 + 0.25 / 1.2)
    fractions = [trapezoid_fraction(t, 0.1, 0.25, 1.2) for t in np.linspace(0, total, 200)]
    assert fractions[0] == 0.0 and fractions[-1] == pytest.approx(1.0)
    assert np.all(np.diff(fractions) >= 0)
    short = trapezoid_duration(0.001, 0.25, 1.2)  # never reaches cruise speed
    assert short == pytest.approx(2 * np.sqrt(0.001 / 1.2))


def test_linear_move_keeps_the_tcp_on_the_segment():
    t_flange_tcp = pose_to_matrix(np.array(TCP))
    start = ur5e.forward(HOME) @ t_flange_tcp
    goal = start.copy()
    goal[:3, 3] += [0.05, -0.03, -0.04]
    move = LinearMove(start, goal, t_flange_tcp, 0.25, 1.2)
    q = HOME.copy()
    direction = (goal[:3, 3] - start[:3, 3]) / np.linalg.norm(goal[:3, 3] - start[:3, 3])
    while not move.finished:
        q = move.advance(q, np.zeros(6), 0.002)
        offset = (ur5e.forward(q) @ t_flange_tcp)[:3, 3] - start[:3, 3]
        assert np.linalg.norm(offset - direction * (offset @ direction)) < 1e-9
    np.testing.assert_allclose((ur5e.forward(q) @ t_flange_tcp)[:3, 3], goal[:3, 3], atol=1e-9)
    assert move.duration_s == pytest.approx(
        trapezoid_duration(np.linalg.norm(goal[:3, 3] - start[:3, 3]), 0.25, 1.2)
    )


def test_servo_tracker_settles_on_the_setpoint_and_respects_the_speed_limit():
    setpoint = HOME + 0.05
    tracker = ServoTracker(setpoint, lookahead_s=0.1, gain=300)
    q, steps = HOME.copy(), []
    for _ in range(1000):
        q_next = tracker.advance(q, np.zeros(6), 0.002)
        steps.append(np.max(np.abs(q_next - q)))
        q = q_next
    np.testing.assert_allclose(q, setpoint, atol=1e-6)
    assert max(steps) <= 3.14 * 0.002 + 1e-12
    faster = ServoTracker(setpoint, lookahead_s=0.03, gain=2000)
    assert faster.tau_s < tracker.tau_s


def _controller(unlock_delay_s: float = 0.0) -> URController:
    return URController(KinematicBackend(HOME), TCP, unlock_delay_s=unlock_delay_s)


def test_protective_stop_halts_the_program_and_unlock_waits_the_delay():
    ctrl = _controller(unlock_delay_s=0.05)
    ctrl.load_program(ControlScript())
    assert ctrl.runtime_state == 2 and ctrl.regs.out_int[0] == READY
    ctrl.protective_stop("test")
    assert ctrl.safety_mode == SAFETY_PROTECTIVE and ctrl.runtime_state == 1
    assert ctrl.unlock_protective_stop().startswith("Cannot unlock protective stop until 0.05s")
    ctrl.load_program(ControlScript())  # a program cannot start in a protective stop
    assert ctrl.program is None
    time.sleep(0.06)
    assert ctrl.unlock_protective_stop() == "Protective stop releasing"
    ctrl.load_program(ControlScript())
    assert ctrl.runtime_state == 2


def test_the_register_loop_answers_done_and_waits_for_the_clear():
    ctrl = _controller()
    ctrl.load_program(ControlScript())
    goal = HOME + np.array([0.02, 0, 0, 0, 0, 0])
    ctrl.write_inputs(
        {
            "input_int_register_0": 1,
            "input_int_register_1": 0,
            "input_double_register_6": 1.0,
            "input_double_register_7": 2.0,
            **{f"input_double_register_{i}": goal[i] for i in range(6)},
        }
    )
    ctrl.tick()
    assert ctrl.regs.out_int[0] == READY  # moving: DONE only on arrival
    for _ in range(500):
        ctrl.tick()
        if ctrl.regs.out_int[0] == 2:
            break
    assert ctrl.regs.out_int[0] == 2
    np.testing.assert_allclose(ctrl.backend.actual()[0], goal, atol=1e-12)
    ctrl.tick()
    assert ctrl.regs.out_int[0] == 2  # the command is still in the register: nothing runs twice
    ctrl.write_inputs({"input_int_register_0": 0})
    ctrl.tick()
    assert ctrl.regs.out_int[0] == READY
