"""The ``Gripper`` contract, one suite over the twin gripper and the real RG6 driver against the emulator.

``real`` is ``RG6Gripper`` over pymodbus talking to the RG6 emulator process (4x time scale). The grip
test puts an object between the fingers: on the twin the arm is placed so the fingertips straddle the
50 mm cube; on the emulator a 50 mm object is switched in.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers_contract import CUBE_WIDTH_MM, SIM_PROFILE, Rig, rg6_emulator_lifetime

from app.cell_factory import MonotonicClock
from app.config import load_profile
from app.errors import SafetyError
from app.hw.contracts import Gripper, GripperState

pytestmark = pytest.mark.timeout(120)

FORCE_N = 40.0
WIDTH_TOLERANCE_MM = 1.5
GRIP_TOLERANCE_MM = 3.0


@pytest.fixture(scope="module", params=["twin", "real"])
def gripper_rig(request):
    profile = load_profile(SIM_PROFILE)
    if request.param == "twin":
        from app.sim import build_twin_cell

        twin = build_twin_cell(profile)
        yield Rig("twin", twin.gripper, twin.clock, twin=twin)
        twin.close()
        return
    from app.hw.rg6 import RG6Gripper

    for emulator in rg6_emulator_lifetime():
        cfg = dataclasses.replace(profile.gripper, host=emulator.host, port=emulator.port, timeout_s=5.0)
        gripper = RG6Gripper(cfg)
        gripper.connect()
        try:
            yield Rig("real", gripper, MonotonicClock(), emulator=emulator)
        finally:
            gripper.close()


def test_read_state_is_a_timestamped_snapshot(gripper_rig):
    gripper = gripper_rig.device
    assert isinstance(gripper, Gripper)
    assert gripper.max_width_mm == 160.0 and gripper.max_force_n == 120.0
    first = gripper.read_state()
    assert isinstance(first, GripperState)
    assert 0.0 <= first.width_mm <= gripper.max_width_mm
    assert not first.busy and not first.safety_error
    with pytest.raises(dataclasses.FrozenInstanceError):
        first.width_mm = 1.0  # type: ignore[misc]
    gripper_rig.wait(0.01)
    second = gripper.read_state()
    assert second.timestamp_s > first.timestamp_s
    assert abs(second.timestamp_s - gripper_rig.clock.now()) < 0.5  # stamped on the cell clock


@pytest.mark.parametrize("width_mm", [60.0, 100.0])
def test_move_reaches_the_width_and_reports_no_grip(gripper_rig, width_mm):
    state = gripper_rig.device.move(width_mm, FORCE_N, wait=True)
    assert abs(state.width_mm - width_mm) <= WIDTH_TOLERANCE_MM, state
    assert not state.busy and not state.grip_detected
    assert state.target_force_n == pytest.approx(FORCE_N)
    again = gripper_rig.device.read_state()
    assert abs(again.width_mm - state.width_mm) <= 0.5  # it stays there


def test_closing_on_an_object_reports_a_grip_at_its_width(gripper_rig):
    gripper = gripper_rig.device
    gripper.move(100.0, FORCE_N)
    with gripper_rig.object_between_fingers(CUBE_WIDTH_MM):
        state = gripper.move(0.0, FORCE_N, wait=True)
        assert state.grip_detected and not state.busy, state
        assert abs(state.width_mm - CUBE_WIDTH_MM) <= GRIP_TOLERANCE_MM, state
        released = gripper.move(100.0, FORCE_N, wait=True)
        assert not released.grip_detected and abs(released.width_mm - 100.0) <= WIDTH_TOLERANCE_MM


@pytest.mark.parametrize(
    ("width_mm", "force_n", "what"),
    [(170.0, FORCE_N, "width"), (-5.0, FORCE_N, "width"), (float("nan"), FORCE_N, "width"),
     (50.0, 500.0, "force")],
)  # fmt: skip
def test_out_of_range_commands_are_refused_and_nothing_moves(gripper_rig, width_mm, force_n, what):
    gripper = gripper_rig.device
    before = gripper.read_state().width_mm
    with pytest.raises(SafetyError, match=what):
        gripper.move(width_mm, force_n)
    gripper_rig.wait(0.1)
    after = gripper.read_state()
    assert not after.busy and abs(after.width_mm - before) <= 0.5
    assert np.isfinite(after.width_mm)
