"""The twin verifier on real misses, made physically on the twin (not by faking the object's pose).

Each case puts the TCP at the grasp height (``pregrasp_pose_above(object, 0)``: the TCP at the object
centre), lets the verifier note the object's rest height, closes the RG6, lifts ``controller.lift_m`` and
samples the verifier through ``controller.hold_s`` as the grasp stage does (every 10 cycles, and last):

- centred: the control case, held;
- the object was not where the TCP went (moved 6 cm aside with ``place_object``): the fingers close on
  air, the object stays on the table: not held, "not lifted";
- the TCP 26 mm aside along the fingers' pads (tool y, across the closing direction x): the fingers grip
  the cube's edge and really lift it (the RG6 reports a grip at the cube's 50 mm), but its centre hangs
  26 mm off the tool axis, more than ``controller.finger_tolerance_m`` (20 mm): not held, "not between
  the fingers". The twin holds it there steadily: tried at 22-30 mm aside, the cube rose with the TCP
  (59.7 of 60 mm) and stayed within 0.2 mm of its offset through the hold; the verifier failed every
  sample. The verifier was right in every case tried: nothing in it needed fixing.
"""

from __future__ import annotations

import dataclasses
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from app.control.grasping.verify import TwinVerifier, build_verifier
from app.control.p0 import pregrasp_pose_above
from app.geometry import pose_to_matrix
from app.kinematics import inverse

LIFT_SPEED_MPS = 0.1
SAMPLE_CYCLES = 10  # the grasp stage samples the verifier every 10 control cycles
MISS_ASIDE_M = 0.06  # the object moved this far (base y): the open fingers descend clear of it
OFF_AXIS_M = 0.026  # TCP offset along tool y: the pads (22 mm wide) still overlap the cube's edge


def teleport_tcp(cell, tcp_pose: np.ndarray) -> None:
    t_flange_tcp = pose_to_matrix(np.r_[cell.profile.arm.tcp_offset_m, 0.0, 0.0, 0.0])
    target = pose_to_matrix(tcp_pose) @ np.linalg.inv(t_flange_tcp)
    cell.set_joints(inverse(target, cell.arm.read_state().joints_rad))


def grasp_lift_and_hold(cell, tcp_pose: np.ndarray) -> tuple[TwinVerifier, list[str | None], bool]:
    """Close at ``tcp_pose``, lift, hold: the verifier, its reasons sampled over the hold (None =
    passes) and whether the gripper reported a grip."""
    cfg = cell.profile.controller
    teleport_tcp(cell, tcp_pose)
    verifier = build_verifier("auto", cell.as_cell(), lambda: cell.arm.read_state().tcp_pose_in_base, cfg)
    assert isinstance(verifier, TwinVerifier)  # "auto" on the twin: its ground truth
    verifier.before_grasp()
    grip = cell.gripper.move(cfg.close_width_mm, cell.profile.gripper.grip_force_n)
    start = cell.arm.read_state().tcp_pose_in_base.copy()
    target = start.copy()
    steps = round(cfg.lift_m / (LIFT_SPEED_MPS * cell.arm.period_s))
    for k in range(1, steps + 1):
        target[2] = start[2] + cfg.lift_m * k / steps
        cell.arm.servo_tcp(target)
        cell.arm.wait_period()
    cycles = max(1, round(cfg.hold_s / cell.arm.period_s))
    reasons = []
    for cycle in range(cycles + 1):
        if cycle % SAMPLE_CYCLES == 0 or cycle == cycles:
            reasons.append(verifier.check_now())
        cell.arm.servo_tcp(target)
        cell.arm.wait_period()
    return verifier, reasons, grip.grip_detected


@pytest.fixture
def twin(cell):
    """The module's twin, reset (object at its place, gripper open); opened again afterwards."""
    cell.reset()
    yield cell
    cell.gripper.move(cell.profile.gripper.open_width_mm, cell.profile.gripper.grip_force_n)
    cell.reset()


def test_a_centred_grasp_is_held(twin):
    cfg = twin.profile.controller
    verifier, reasons, gripped = grasp_lift_and_hold(twin, pregrasp_pose_above(twin.object_pose_in_base(), 0))
    assert gripped and reasons == [None] * len(reasons)
    assert verifier.details()["object_lift_m"] >= cfg.success_lift_m
    assert verifier.details()["object_off_axis_m"] < 0.002


def test_fingers_closing_on_air_leave_the_object_on_the_table_not_held(twin):
    cfg = twin.profile.controller
    aim = pregrasp_pose_above(twin.object_pose_in_base(), 0)  # where the object was
    rest = twin.object_pose_in_base()
    twin.place_object(rest[:2] + np.array([0.0, MISS_ASIDE_M]), 0.0)
    twin.clock.sleep(0.05)
    placed = twin.object_pose_in_base()
    verifier, reasons, gripped = grasp_lift_and_hold(twin, aim)
    assert not gripped  # the fingers met nothing
    assert all(r is not None for r in reasons)  # every sample of the hold fails, the first included
    assert "it was not lifted" in reasons[0] and "controller.success_lift_m" in reasons[0]
    details = verifier.details()
    assert abs(details["object_lift_m"]) < 0.001  # still on the table ...
    assert np.linalg.norm(twin.object_pose_in_base()[:3] - placed[:3]) < 0.001  # ... where it was put
    assert details["object_along_axis_m"] == pytest.approx(cfg.lift_m, abs=0.003)  # the TCP rose alone


def test_an_object_held_off_axis_beyond_the_finger_tolerance_is_not_held(twin):
    cfg = twin.profile.controller
    assert cfg.finger_tolerance_m + 0.005 < OFF_AXIS_M  # well beyond the tolerance, not at its edge
    aim = pregrasp_pose_above(twin.object_pose_in_base(), 0)
    aim[:3] += pose_to_matrix(aim)[:3, :3] @ np.array([0.0, OFF_AXIS_M, 0.0])  # along the pads, tool y
    verifier, reasons, gripped = grasp_lift_and_hold(twin, aim)
    details = verifier.details()
    # physically held: gripped, lifted with the TCP, and still hanging off-axis at the end of the hold
    assert gripped and twin.gripper.read_state().grip_detected
    assert details["object_lift_m"] == pytest.approx(cfg.lift_m, abs=0.003)
    assert details["object_off_axis_m"] == pytest.approx(OFF_AXIS_M, abs=0.002)
    # ... and not between the fingers by the verifier's rule, at every sample
    assert all(r is not None for r in reasons)
    assert "not between the fingers" in reasons[0] and "controller.finger_tolerance_m" in reasons[0]
    # the tolerance is what fails it: a verifier allowing 30 mm passes the same lifted grasp
    wider = TwinVerifier(twin, verifier.tcp_pose, dataclasses.replace(cfg, finger_tolerance_m=0.03))
    wider.rest_z_m = verifier.rest_z_m
    assert wider.check_now() is None
