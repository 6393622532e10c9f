"""OnRobot RG6 register map and unit conversion (connectivity guide 3.1.5.8); no pymodbus here.

Registers hold 1/10 mm and 1/10 N; 258, 263, 264 and 275 are signed 16-bit. The driver converts at this
boundary so nothing above it sees raw device units.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from app.errors import SafetyError

REG_TARGET_FORCE = 0
REG_TARGET_WIDTH = 1
REG_CONTROL = 2
REG_STATUS_BLOCK = 258  # one FC3 read of 258..275 (18 registers), as OnRobot's own ROS node does
STATUS_BLOCK_COUNT = 18
REG_FINGERTIP_OFFSET = 258
REG_DEPTH = 263
REG_RELATIVE_DEPTH = 264
REG_WIDTH = 267
REG_STATUS = 268
REG_WIDTH_WITH_OFFSET = 275
REG_SET_FINGERTIP_OFFSET = 1031
REG_PRODUCT_CODE = 1536
REG_FIRMWARE = 1540  # high byte major, low byte minor; 1541 build
REG_SERIAL = 1545  # 16 registers, 2 ASCII characters each
SERIAL_COUNT = 16

CONTROL_GRIP = 1
CONTROL_STOP = 8
CONTROL_GRIP_WITH_OFFSET = 16

PRODUCT_CODES = {0x20: "RG2", 0x21: "RG6", 0x22: "RG2-FT"}
PRODUCT_CODE_RG6 = 0x21

# Hardware register ranges of the RG6 (the profile may narrow them, never widen them).
RG6_WIDTH_RANGE_MM = (0.0, 160.0)
RG6_FORCE_RANGE_N = (0.0, 120.0)


def s16(raw: int) -> int:
    """A register read as two's complement."""
    raw &= 0xFFFF
    return raw - 0x10000 if raw & 0x8000 else raw


def u16(value: int) -> int:
    """A signed value written as a register."""
    if not -0x8000 <= value <= 0x7FFF:
        raise ValueError(f"{value} does not fit a signed 16-bit register")
    return value & 0xFFFF


def tenths(value: float) -> int:
    return round(value * 10.0)


@dataclass(frozen=True)
class RG6Status:
    """One read of the status block, in mm; ``timestamp_s`` is time.monotonic() when it arrived."""

    timestamp_s: float
    width_mm: float  # between the aluminium fingers (267)
    width_with_offset_mm: float  # between the fingertips (275): what GripperState reports
    fingertip_offset_mm: float
    depth_mm: float
    relative_depth_mm: float
    status_bits: int
    busy: bool
    grip_detected: bool
    s1_pushed: bool
    s1_triggered: bool
    s2_pushed: bool
    s2_triggered: bool
    safety_error: bool  # bit 6: a switch was pressed at power-on

    @property
    def motion_blocked(self) -> bool:
        """True when the gripper will not move until a tool power cycle."""
        return self.safety_error or self.s1_triggered or self.s2_triggered

    def describe_fault(self) -> str:
        names = [
            name
            for name, on in (
                ("safety error (switch pressed at power-on)", self.safety_error),
                ("safety circuit 1 triggered", self.s1_triggered),
                ("safety circuit 2 triggered", self.s2_triggered),
                ("switch 1 pushed", self.s1_pushed),
                ("switch 2 pushed", self.s2_pushed),
            )
            if on
        ]
        return ", ".join(names) or "no fault"


def parse_status_block(registers: list[int], timestamp_s: float | None = None) -> RG6Status:
    """Decode registers 258..275 (18 values)."""
    if len(registers) != STATUS_BLOCK_COUNT:
        raise ValueError(f"status block needs {STATUS_BLOCK_COUNT} registers, got {len(registers)}")

    def reg(address: int) -> int:
        return registers[address - REG_STATUS_BLOCK]

    bits = reg(REG_STATUS)
    return RG6Status(
        timestamp_s=time.monotonic() if timestamp_s is None else timestamp_s,
        width_mm=reg(REG_WIDTH) / 10.0,
        width_with_offset_mm=s16(reg(REG_WIDTH_WITH_OFFSET)) / 10.0,
        fingertip_offset_mm=s16(reg(REG_FINGERTIP_OFFSET)) / 10.0,
        depth_mm=s16(reg(REG_DEPTH)) / 10.0,
        relative_depth_mm=s16(reg(REG_RELATIVE_DEPTH)) / 10.0,
        status_bits=bits,
        busy=bool(bits & 0x01),
        grip_detected=bool(bits & 0x02),
        s1_pushed=bool(bits & 0x04),
        s1_triggered=bool(bits & 0x08),
        s2_pushed=bool(bits & 0x10),
        s2_triggered=bool(bits & 0x20),
        safety_error=bool(bits & 0x40),
    )


def decode_serial(registers: list[int]) -> str:
    raw = b"".join(bytes(((r >> 8) & 0xFF, r & 0xFF)) for r in registers)
    return raw.split(b"\0", 1)[0].decode("ascii", "replace").strip()


def check_command(width_mm: float, force_n: float, max_width_mm: float, max_force_n: float) -> None:
    """SafetyError naming the value and the allowed range for a width or force the profile forbids."""
    width_hi = min(max_width_mm, RG6_WIDTH_RANGE_MM[1])
    force_hi = min(max_force_n, RG6_FORCE_RANGE_N[1])
    if not (RG6_WIDTH_RANGE_MM[0] <= width_mm <= width_hi):  # also false for NaN
        raise SafetyError(
            f"gripper width {width_mm} mm is outside the allowed range [0, {width_hi:g}] mm "
            f"(gripper.max_width_mm and the RG6 stroke): command a width inside it"
        )
    if not (RG6_FORCE_RANGE_N[0] <= force_n <= force_hi):
        raise SafetyError(
            f"gripper force {force_n} N is outside the allowed range [0, {force_hi:g}] N "
            f"(gripper.max_force_n and the RG6 limit): command a force inside it"
        )
