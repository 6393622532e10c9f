"""The RG6 register map, as the driver and as the emulator have it, against the documented table.

The driver (app/hw/rg6_registers.py) and the emulator (app/sim/emulators/rg6_server.py) keep their own
copies of the map on purpose: the emulator is an independent reading of the manual, so a driver mistake is
not reproduced by the thing that tests it. This test holds the documented table itself and checks both
against it, address by address.

The numbers below are copied by hand from the project's research note on the RG6 (rg6_modbus.md), which
cites OnRobot's "Connectivity Guide for Modbus RTU and TCP" §3.1.5.8 (RG2/6). The note is not read at run
time: the product and its tests do not depend on it being present.
"""

from __future__ import annotations

import pytest

from app.hw import rg6_registers as drv
from app.sim.emulators import rg6_model as emu_model
from app.sim.emulators import rg6_server as emu

# rg6_modbus.md §3 "Register map (RG2/RG6, holding registers)": name -> (first address, registers).
DOCUMENTED_REGISTERS = {
    "target force": (0, 1),
    "target width": (1, 1),
    "control": (2, 1),
    "fingertip offset": (258, 1),
    "actual depth": (263, 1),
    "actual relative depth": (264, 1),
    "actual width": (267, 1),
    "status": (268, 1),
    "actual width with offset": (275, 1),
    "set fingertip offset": (1031, 1),
    "product code": (1536, 1),
    "firmware major/minor": (1540, 1),
    "firmware build": (1541, 1),
    "serial number": (1545, 16),  # 1545-1560, 2 ASCII characters per register
}
# rg6_modbus.md §2 "Function codes" (How drivers read) and §10.2: the status is read as one block of 18
# registers, 258-275, the first to the last read-only register of §3 (the gaps read as 0).
DOCUMENTED_STATUS_BLOCK = (258, 18)
# rg6_modbus.md §3 row 2 and §4 "Control command semantics".
DOCUMENTED_CONTROL = {"grip": 1, "stop": 8, "grip with offset": 16}
# rg6_modbus.md §5 "Status register 268 (bitfield)": name -> mask.
DOCUMENTED_STATUS_BITS = {
    "busy": 0x01,
    "grip detected": 0x02,
    "S1 pushed": 0x04,
    "S1 triggered": 0x08,
    "S2 pushed": 0x10,
    "S2 triggered": 0x20,
    "safety error": 0x40,
}
# rg6_modbus.md §3 row 1536 (product code).
DOCUMENTED_PRODUCT_CODES = {0x20: "RG2", 0x21: "RG6", 0x22: "RG2-FT"}
# rg6_modbus.md §3 rows 0 and 1 (and §9): the RG6's register ranges, in 1/10 N and 1/10 mm.
DOCUMENTED_RG6_FORCE_RANGE = (0, 1200)
DOCUMENTED_RG6_WIDTH_RANGE = (0, 1600)
# rg6_modbus.md §3, the "Unit / scaling" column: the registers read as signed 16-bit.
DOCUMENTED_SIGNED_STATUS_REGISTERS = {258, 263, 264, 275}  # 275: "treat it as signed to be safe"

DRIVER_REGISTERS = {
    "target force": (drv.REG_TARGET_FORCE, 1),
    "target width": (drv.REG_TARGET_WIDTH, 1),
    "control": (drv.REG_CONTROL, 1),
    "fingertip offset": (drv.REG_FINGERTIP_OFFSET, 1),
    "actual depth": (drv.REG_DEPTH, 1),
    "actual relative depth": (drv.REG_RELATIVE_DEPTH, 1),
    "actual width": (drv.REG_WIDTH, 1),
    "status": (drv.REG_STATUS, 1),
    "actual width with offset": (drv.REG_WIDTH_WITH_OFFSET, 1),
    "set fingertip offset": (drv.REG_SET_FINGERTIP_OFFSET, 1),
    "product code": (drv.REG_PRODUCT_CODE, 1),
    "firmware major/minor": (drv.REG_FIRMWARE, 1),
    "firmware build": (drv.REG_FIRMWARE + 1, 1),  # the driver reads both with one 2-register request
    "serial number": (drv.REG_SERIAL, drv.SERIAL_COUNT),
}
EMULATOR_REGISTERS = {
    "target force": (emu.REG_TARGET_FORCE, 1),
    "target width": (emu.REG_TARGET_WIDTH, 1),
    "control": (emu.REG_CONTROL, 1),
    "fingertip offset": (emu.REG_FINGERTIP_OFFSET, 1),
    "actual depth": (emu.REG_DEPTH, 1),
    "actual relative depth": (emu.REG_RELATIVE_DEPTH, 1),
    "actual width": (emu.REG_WIDTH, 1),
    "status": (emu.REG_STATUS, 1),
    "actual width with offset": (emu.REG_WIDTH_WITH_OFFSET, 1),
    "set fingertip offset": (emu.REG_SET_FINGERTIP_OFFSET, 1),
    "product code": (emu.REG_PRODUCT_CODE, 1),
    "firmware major/minor": (emu.REG_FIRMWARE, 1),
    "firmware build": (emu.REG_FIRMWARE_BUILD, 1),
    "serial number": (emu.REG_SERIAL_FIRST, emu.SERIAL_REGISTERS),
}
# the RG6Status field the driver decodes each documented status bit into
DRIVER_STATUS_FIELDS = {
    "busy": "busy",
    "grip detected": "grip_detected",
    "S1 pushed": "s1_pushed",
    "S1 triggered": "s1_triggered",
    "S2 pushed": "s2_pushed",
    "S2 triggered": "s2_triggered",
    "safety error": "safety_error",
}
EMULATOR_STATUS_BITS = {  # the emulator only produces these three
    "busy": emu.BIT_BUSY,
    "grip detected": emu.BIT_GRIP_DETECTED,
    "safety error": emu.BIT_SAFETY_ERROR,
}


def test_both_name_every_documented_register():
    assert DRIVER_REGISTERS.keys() == DOCUMENTED_REGISTERS.keys()
    assert EMULATOR_REGISTERS.keys() == DOCUMENTED_REGISTERS.keys()


@pytest.mark.parametrize("name", DOCUMENTED_REGISTERS)
def test_register_address_matches_the_documented_table(name):
    documented = DOCUMENTED_REGISTERS[name]
    assert DRIVER_REGISTERS[name] == documented, f"driver: {name}"
    assert EMULATOR_REGISTERS[name] == documented, f"emulator: {name}"


def test_status_block_spans_the_documented_read_only_registers():
    assert (drv.REG_STATUS_BLOCK, drv.STATUS_BLOCK_COUNT) == DOCUMENTED_STATUS_BLOCK
    assert (emu.REG_STATUS_FIRST, emu.REG_STATUS_COUNT) == DOCUMENTED_STATUS_BLOCK
    first, count = DOCUMENTED_STATUS_BLOCK
    read_only = [
        DOCUMENTED_REGISTERS[name][0]
        for name in (
            "fingertip offset",
            "actual depth",
            "actual relative depth",
            "actual width",
            "status",
            "actual width with offset",
        )
    ]
    assert (min(read_only), max(read_only)) == (first, first + count - 1)


def test_control_values_match_the_documented_table():
    driver = {
        "grip": drv.CONTROL_GRIP,
        "stop": drv.CONTROL_STOP,
        "grip with offset": drv.CONTROL_GRIP_WITH_OFFSET,
    }
    emulator = {
        "grip": emu.CONTROL_GRIP,
        "stop": emu.CONTROL_STOP,
        "grip with offset": emu.CONTROL_GRIP_WITH_OFFSET,
    }
    assert driver == DOCUMENTED_CONTROL
    assert emulator == DOCUMENTED_CONTROL


def _status_block(values: dict[int, int]) -> list[int]:
    """The documented status block with these registers set (address -> raw value), the rest 0."""
    first, count = DOCUMENTED_STATUS_BLOCK
    return [values.get(address, 0) for address in range(first, first + count)]


@pytest.mark.parametrize("name", DOCUMENTED_STATUS_BITS)
def test_driver_decodes_each_documented_status_bit(name):
    status_address = DOCUMENTED_REGISTERS["status"][0]
    status = drv.parse_status_block(_status_block({status_address: DOCUMENTED_STATUS_BITS[name]}), 0.0)
    flags = {doc: getattr(status, field) for doc, field in DRIVER_STATUS_FIELDS.items()}
    assert flags == {doc: doc == name for doc in DOCUMENTED_STATUS_BITS}
    assert status.status_bits == DOCUMENTED_STATUS_BITS[name]


@pytest.mark.parametrize("name", EMULATOR_STATUS_BITS)
def test_emulator_status_bits_match_the_documented_table(name):
    assert EMULATOR_STATUS_BITS[name] == DOCUMENTED_STATUS_BITS[name]


def test_driver_reads_the_documented_signed_registers_as_signed():
    first, count = DOCUMENTED_STATUS_BLOCK
    status = drv.parse_status_block(_status_block(dict.fromkeys(range(first, first + count), 0xFFFF)), 0.0)
    decoded = {
        DOCUMENTED_REGISTERS["fingertip offset"][0]: status.fingertip_offset_mm,
        DOCUMENTED_REGISTERS["actual depth"][0]: status.depth_mm,
        DOCUMENTED_REGISTERS["actual relative depth"][0]: status.relative_depth_mm,
        DOCUMENTED_REGISTERS["actual width"][0]: status.width_mm,
        DOCUMENTED_REGISTERS["actual width with offset"][0]: status.width_with_offset_mm,
    }
    for address, value_mm in decoded.items():
        expected = -0.1 if address in DOCUMENTED_SIGNED_STATUS_REGISTERS else 6553.5
        assert value_mm == pytest.approx(expected), address


def test_product_codes_match_the_documented_table():
    assert drv.PRODUCT_CODES == DOCUMENTED_PRODUCT_CODES
    assert DOCUMENTED_PRODUCT_CODES[drv.PRODUCT_CODE_RG6] == "RG6"
    assert DOCUMENTED_PRODUCT_CODES[emu.PRODUCT_CODE_RG6] == "RG6"
    assert DOCUMENTED_PRODUCT_CODES[emu.EmulatorIdentity().product_code] == "RG6"


def test_rg6_ranges_match_the_documented_table():
    assert tuple(drv.tenths(v) for v in drv.RG6_FORCE_RANGE_N) == DOCUMENTED_RG6_FORCE_RANGE
    assert tuple(drv.tenths(v) for v in drv.RG6_WIDTH_RANGE_MM) == DOCUMENTED_RG6_WIDTH_RANGE
    assert drv.tenths(emu_model.RG6_MAX_FORCE_N) == DOCUMENTED_RG6_FORCE_RANGE[1]
    assert drv.tenths(emu_model.RG6_MAX_WIDTH_MM) == DOCUMENTED_RG6_WIDTH_RANGE[1]
