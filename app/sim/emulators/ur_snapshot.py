"""The per-cycle snapshot of everything RTDE can publish, and the lookup of one output field in it.

Fields that never change in the emulator (voltages, temperatures, the accelerometer at rest) are built
once; the cycle updates the moving ones in place. Registers are read live under the controller lock.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from app.sim.emulators.ur_controller import URController

JOINT_RUNNING_MODE = 253


def static_snapshot() -> dict[str, object]:
    zeros6, zeros3 = [0.0] * 6, [0.0] * 3
    return {
        "target_qdd": zeros6,
        "target_current": zeros6,
        "target_moment": zeros6,
        "actual_current": zeros6,
        "joint_control_output": zeros6,
        "actual_TCP_force": zeros6,
        "ft_raw_wrench": zeros6,
        "payload_inertia": zeros6,
        "actual_current_as_torque": zeros6,
        "actual_digital_input_bits": 0,
        "actual_digital_output_bits": 0,
        "joint_temperatures": [30.0] * 6,
        "actual_execution_time": 0.3,
        "joint_mode": [JOINT_RUNNING_MODE] * 6,
        "actual_tool_accelerometer": [0.0, 0.0, 9.81],
        "speed_scaling": 1.0,
        "target_speed_fraction": 1.0,
        "speed_scaling_combined": 1.0,
        "actual_momentum": 0.0,
        "actual_main_voltage": 48.0,
        "actual_robot_voltage": 48.0,
        "actual_robot_current": 0.8,
        "actual_joint_voltage": [48.0] * 6,
        "standard_analog_input0": 0.0,
        "standard_analog_input1": 0.0,
        "standard_analog_output0": 0.0,
        "standard_analog_output1": 0.0,
        "elbow_position": zeros3,
        "elbow_velocity": zeros3,
        "tool_mode": 0,
        "tool_analog_input0": 0.0,
        "tool_analog_input1": 0.0,
        "tool_output_voltage": 0.0,
        "tool_output_current": 0.0,
        "tool_temperature": 30.0,
        "analog_io_types": 0,
        "tool_analog_input_types": 0,
        "output_bit_registers0_to_31": 0,
        "output_bit_registers32_to_63": 0,
    }


def update_snapshot(snapshot: dict[str, object], moving: dict[str, object]) -> None:
    snapshot.update(moving)


def field_reader(name: str) -> Callable[[URController, dict[str, object]], object]:
    """A reader for one output field, resolved once per recipe: ``reader(ctrl, snapshot) -> value``.

    Registers are read live from ``ctrl.regs`` (call it under the controller lock).
    """
    kind, _, index = name.rpartition("_")
    if kind in _REGISTER_LISTS:
        attr, slot = _REGISTER_LISTS[kind], int(index)
        return lambda ctrl, snapshot: getattr(ctrl.regs, attr)[slot]
    if "bit_register" in name:
        return lambda ctrl, snapshot: False
    return lambda ctrl, snapshot: snapshot[name] if name in snapshot else ctrl.regs.in_other.get(name, 0)


_REGISTER_LISTS = {
    "output_int_register": "out_int",
    "output_double_register": "out_double",
    "input_int_register": "in_int",
    "input_double_register": "in_double",
}
