"""The RG6 driver through the real pymodbus client against the emulator process on loopback."""

from __future__ import annotations

import socket
import time

import pytest
from rg6_fixtures import rg6_emulator, rg6_emulator_factory  # noqa: F401 (fixtures)

from app.config.schema import GripperConfig
from app.errors import HardwareError, SafetyError
from app.hw.contracts import Gripper
from app.hw.rg6 import RG6Gripper


def make_gripper(port: int, **overrides) -> RG6Gripper:
    cfg = GripperConfig(host="127.0.0.1", port=port, **overrides)
    return RG6Gripper(cfg, request_timeout_s=0.5)


@pytest.fixture
def gripper(rg6_emulator):  # noqa: F811
    rg6_emulator.command("object none")
    g = make_gripper(rg6_emulator.port)
    g.connect()
    g.move(160.0, 40.0)
    yield g
    g.close()


def test_implements_the_gripper_contract_and_identifies(gripper):
    assert isinstance(gripper, Gripper)
    assert gripper.info.product == "RG6"
    assert gripper.info.serial.startswith("RG6-EMULATOR")
    state = gripper.read_state()
    assert state.width_mm == pytest.approx(160.0, abs=0.5)
    assert abs(state.timestamp_s - time.monotonic()) < 1.0


def test_grips_a_40mm_object_at_40mm_with_grip_detected(gripper, rg6_emulator):  # noqa: F811
    rg6_emulator.command("object 40")
    state = gripper.move(30.0, 40.0)  # external grip: command below the object width
    assert not state.busy
    assert state.grip_detected
    assert state.width_mm == pytest.approx(40.0, abs=1.0)
    assert state.target_force_n == 40.0


def test_closes_fully_without_object_and_detects_no_grip(gripper):
    state = gripper.move(0.0, 20.0)
    assert not state.busy
    assert not state.grip_detected
    assert state.width_mm == pytest.approx(0.0, abs=1.0)
    assert gripper.move(85.0, 20.0).width_mm == pytest.approx(85.0, abs=1.0)


def test_a_move_while_busy_stops_first_and_lands_on_the_new_target(gripper):
    started = gripper.move(10.0, 20.0, wait=False)
    assert started.width_mm > 100.0  # returned at once
    deadline = time.monotonic() + 2.0
    while not gripper.read_state().busy and time.monotonic() < deadline:
        pass
    state = gripper.move(120.0, 20.0)  # would be ignored by the gripper without the stop
    assert state.width_mm == pytest.approx(120.0, abs=1.0)


def test_the_busy_race_does_not_end_a_move_early(rg6_emulator_factory):  # noqa: F811
    # Busy reads 0 for 0.15 s after each command: a naive "poll until not busy" would return at 160 mm.
    emulator = rg6_emulator_factory("--busy-delay-s", "0.15", "--time-scale", "4")
    g = make_gripper(emulator.port)
    g.connect()
    assert g.move(70.0, 20.0).width_mm == pytest.approx(70.0, abs=1.0)
    g.close()


def test_move_to_the_current_width_returns_without_error(gripper):
    assert gripper.move(160.0, 20.0).width_mm == pytest.approx(160.0, abs=1.0)


@pytest.mark.parametrize(
    ("width_mm", "force_n", "needle"),
    [
        (170.0, 40.0, "gripper width 170.0 mm is outside the allowed range [0, 160] mm"),
        (-1.0, 40.0, "gripper width -1.0 mm is outside"),
        (float("nan"), 40.0, "gripper width nan mm"),
        (50.0, 130.0, "gripper force 130.0 N is outside the allowed range [0, 120] N"),
        (50.0, -5.0, "gripper force -5.0 N"),
    ],
)
def test_refuses_out_of_range_commands_before_sending(width_mm, force_n, needle):
    g = make_gripper(1)  # never connected: the check comes first
    with pytest.raises(SafetyError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        g.move(width_mm, force_n)


def test_profile_limits_narrow_the_range(gripper, rg6_emulator):  # noqa: F811
    g = make_gripper(rg6_emulator.port, max_width_mm=100.0, max_force_n=60.0)
    with pytest.raises(SafetyError, match=r"110.0 mm is outside the allowed range \[0, 100\] mm"):
        g.move(110.0, 20.0)
    with pytest.raises(SafetyError, match=r"\[0, 60\] N"):
        g.move(50.0, 61.0)


def test_refuses_an_rg2_by_product_code(rg6_emulator_factory):  # noqa: F811
    emulator = rg6_emulator_factory("--product-code", "0x20")
    g = make_gripper(emulator.port)
    with pytest.raises(HardwareError, match=r"product code 0x20 \(RG2\), not an RG6"):
        g.connect()


def test_times_out_cleanly_on_a_silent_server(rg6_emulator_factory):  # noqa: F811
    emulator = rg6_emulator_factory("--fault", "silent")
    g = make_gripper(emulator.port)
    t0 = time.monotonic()
    with pytest.raises(HardwareError) as info:
        g.connect()
    assert time.monotonic() - t0 < 5.0
    message = str(info.value)
    assert "no answer from the RG6 at 127.0.0.1:" in message
    assert f"{emulator.port} unit 65 within 0.5 s" in message


def test_a_server_going_silent_after_connect_is_a_clear_error(rg6_emulator_factory):  # noqa: F811
    emulator = rg6_emulator_factory("--time-scale", "4")
    g = make_gripper(emulator.port)
    g.connect()
    emulator.command("fault silent")
    with pytest.raises(HardwareError, match=r"no answer .* while reading the status"):
        g.read_state()
    emulator.command("fault none")
    assert g.read_state().width_mm == pytest.approx(160.0, abs=0.5)  # reconnects on the next use
    g.close()


def test_refused_connection_names_the_endpoint():
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    g = make_gripper(port)
    with pytest.raises(HardwareError, match=f"cannot reach the RG6 Compute Box at 127.0.0.1:{port} unit 65"):
        g.connect()
    with pytest.raises(HardwareError, match="not connected: call connect"):
        g.read_state()


def test_safety_error_is_reported_and_refuses_motion(rg6_emulator_factory):  # noqa: F811
    emulator = rg6_emulator_factory("--fault", "safety")
    g = make_gripper(emulator.port)
    g.connect()
    status = g.read_status()
    assert status.safety_error and status.motion_blocked
    assert g.read_state().safety_error
    with pytest.raises(HardwareError, match="refuses motion: safety error"):
        g.move(50.0, 20.0)
    g.close()


def test_wrong_unit_id_is_a_clear_error(rg6_emulator):  # noqa: F811
    g = make_gripper(rg6_emulator.port, unit_id=66)
    with pytest.raises(HardwareError, match=r"exception 11 .* no tool answers at that unit id"):
        g.connect()


def test_fingertip_offset_is_applied_to_the_reported_width(gripper):
    gripper.set_fingertip_offset(5.0)
    try:
        status = gripper.read_status()
        assert status.fingertip_offset_mm == pytest.approx(5.0)
        assert status.width_with_offset_mm == pytest.approx(status.width_mm - 10.0, abs=0.2)
        assert gripper.move(60.0, 20.0).width_mm == pytest.approx(60.0, abs=1.0)
    finally:
        gripper.set_fingertip_offset(0.0)


def test_a_move_longer_than_the_timeout_raises_and_stops(rg6_emulator_factory):  # noqa: F811
    emulator = rg6_emulator_factory()  # real time: a full close takes ~1.4 s
    g = make_gripper(emulator.port, timeout_s=0.2)
    g.connect()
    with pytest.raises(
        HardwareError, match=r"still busy 0.2 s after the command to 0.0 mm .* it was stopped"
    ):
        g.move(0.0, 20.0)
    state = g.read_state()
    assert not state.busy
    assert 20.0 < state.width_mm < 159.0  # stopped part way
    g.close()
