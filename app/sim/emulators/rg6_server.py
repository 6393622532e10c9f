"""The RG6 Modbus TCP emulator: the OnRobot register map served by pymodbus 3.16's SimData/SimDevice.

Every register access runs ``_action`` before pymodbus answers: reads refresh the status block from the
finger model at that instant, writes to the control register start or stop a motion. The register map
follows OnRobot's connectivity guide (section 3.1.5.8, RG2/6); see docs: rg6_modbus.md section 3.

Faults: ``silent`` accepts TCP and every request but never answers (a hung Compute Box); ``safety`` sets
status bit 6 and refuses motion, as a safety switch pressed at power-on does.
"""

from __future__ import annotations

import asyncio
import ipaddress
import logging
from dataclasses import dataclass

from pymodbus.constants import ExcCodes
from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from app.errors import ConfigError
from app.sim.emulators.rg6_model import FAULTS, RG6FingerModel

log = logging.getLogger(__name__)

REG_TARGET_FORCE = 0
REG_TARGET_WIDTH = 1
REG_CONTROL = 2
REG_STATUS_FIRST = 258  # 258..275, the block OSK reads with one request; the gaps read 0
REG_STATUS_COUNT = 18
REG_FINGERTIP_OFFSET = 258
REG_DEPTH = 263
REG_RELATIVE_DEPTH = 264
REG_WIDTH = 267
REG_STATUS = 268
REG_WIDTH_WITH_OFFSET = 275
REG_SET_FINGERTIP_OFFSET = 1031
REG_PRODUCT_CODE = 1536
REG_FIRMWARE = 1540
REG_FIRMWARE_BUILD = 1541
REG_SERIAL_FIRST = 1545
SERIAL_REGISTERS = 16

CONTROL_GRIP = 1
CONTROL_STOP = 8
CONTROL_GRIP_WITH_OFFSET = 16

BIT_BUSY = 0x01
BIT_GRIP_DETECTED = 0x02
BIT_SAFETY_ERROR = 0x40

PRODUCT_CODE_RG6 = 0x21


@dataclass(frozen=True)
class EmulatorIdentity:
    unit_id: int = 65
    product_code: int = PRODUCT_CODE_RG6
    firmware_major: int = 1
    firmware_minor: int = 10
    firmware_build: int = 7
    serial: str = "RG6-EMULATOR-0001"


def check_loopback(host: str) -> str:
    """The emulator must never be mistaken for the real Compute Box on the cell network."""
    if host == "localhost":
        return "127.0.0.1"
    try:
        is_loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        is_loopback = False
    if not is_loopback:
        raise ConfigError(
            f"the RG6 emulator binds only to a loopback address (127.0.0.0/8 or ::1), got {host!r}: "
            f"use --host 127.0.0.1 so it cannot answer in place of the real Compute Box"
        )
    return host


def to_u16(value: int) -> int:
    """Two's complement for the signed registers (258, 263, 264, 275)."""
    return int(value) & 0xFFFF


def to_s16(raw: int) -> int:
    return raw - 0x10000 if raw & 0x8000 else raw


def _serial_registers(serial: str) -> list[int]:
    text = serial.encode("ascii", "replace")[: 2 * SERIAL_REGISTERS].ljust(2 * SERIAL_REGISTERS, b"\0")
    return [(text[i] << 8) | text[i + 1] for i in range(0, len(text), 2)]


class RG6Emulator:
    """One RG6 behind one Compute Box unit id, served on a loopback TCP port."""

    def __init__(self, model: RG6FingerModel, identity: EmulatorIdentity | None = None, fault: str = "none"):
        self.model = model
        self.identity = identity or EmulatorIdentity()
        self.fault = "none"
        self.set_fault(fault)
        self._server: ModbusTcpServer | None = None
        self._never = asyncio.Event()  # silent requests wait on this forever

    def set_fault(self, fault: str) -> None:
        if fault not in FAULTS:
            raise ConfigError(f"unknown RG6 emulator fault {fault!r}: choose one of {', '.join(FAULTS)}")
        self.fault = fault
        self.model.safety_error = fault == "safety"
        log.info("fault switched to %s", fault)

    def devices(self) -> list[SimDevice]:
        ident = self.identity
        firmware = ((ident.firmware_major & 0xFF) << 8) | (ident.firmware_minor & 0xFF)
        common = [ident.product_code, 0, 0, 0, firmware, ident.firmware_build, 0, 0, 0]
        simdata = [
            SimData(REG_TARGET_FORCE, values=[0, 1600, 0], datatype=DataType.REGISTERS),
            SimData(REG_STATUS_FIRST, count=REG_STATUS_COUNT, datatype=DataType.REGISTERS, readonly=True),
            SimData(REG_SET_FINGERTIP_OFFSET, values=0, datatype=DataType.REGISTERS),
            SimData(
                REG_PRODUCT_CODE,
                values=common + _serial_registers(ident.serial),
                datatype=DataType.REGISTERS,
                readonly=True,
            ),
        ]
        rg6 = SimDevice(id=ident.unit_id, simdata=simdata, action=self._action)
        # Any other unit id: no tool there. The catch-all spans every address because pymodbus checks
        # addresses before the action runs.
        others = SimDevice(
            id=0,
            simdata=[SimData(0, count=65536, datatype=DataType.REGISTERS)],
            action=self._no_tool,
        )
        return [rg6, others]

    async def start(self, host: str, port: int) -> int:
        """Listen on ``host:port`` (port 0 picks a free one); returns the bound port."""
        host = check_loopback(host)
        self._server = ModbusTcpServer(context=self.devices(), address=(host, port))
        await self._server.serve_forever(background=True)
        transport = self._server.transport
        sockets = getattr(transport, "sockets", None) or []
        bound_port = sockets[0].getsockname()[1] if sockets else port
        log.info("RG6 emulator listening on %s:%d unit %d", host, bound_port, self.identity.unit_id)
        return bound_port

    async def stop(self) -> None:
        if self._server is not None:
            await self._server.shutdown()
            self._server = None

    # --- the pymodbus action callback -------------------------------------------------------------------

    async def _action(
        self,
        function_code: int,
        start_address: int,
        address: int,
        count: int,
        registers: list[int],
        set_values: list[int] | list[bool] | None,
    ) -> ExcCodes | None:
        if self.fault == "silent":
            await self._never.wait()  # accepted on TCP, never answered
        if set_values is None:
            self._refresh_status(registers, start_address)
            return None
        return self._on_write(address, [int(v) for v in set_values], registers, start_address)

    async def _no_tool(self, *_args) -> ExcCodes | None:
        if self.fault == "silent":
            await self._never.wait()
        return ExcCodes.GATEWAY_NO_RESPONSE

    def _refresh_status(self, registers: list[int], start: int) -> None:
        r = self.model.readout()
        status = (BIT_BUSY if r.busy else 0) | (BIT_GRIP_DETECTED if r.grip_detected else 0)
        status |= BIT_SAFETY_ERROR if r.safety_error else 0
        values = {
            REG_FINGERTIP_OFFSET: to_u16(round(r.fingertip_offset_mm * 10)),
            REG_DEPTH: to_u16(round(r.depth_mm * 10)),
            REG_RELATIVE_DEPTH: to_u16(round(r.relative_depth_mm * 10)),
            REG_WIDTH: max(0, round(r.width_mm * 10)),
            REG_STATUS: status,
            REG_WIDTH_WITH_OFFSET: to_u16(round(r.width_with_offset_mm * 10)),
        }
        for reg, value in values.items():
            registers[reg - start] = value

    def _on_write(self, address: int, values: list[int], registers: list[int], start: int) -> ExcCodes | None:
        written = dict(zip(range(address, address + len(values)), values, strict=True))
        if written.get(REG_TARGET_FORCE, 0) > 1200 or written.get(REG_TARGET_WIDTH, 0) > 1600:
            return ExcCodes.ILLEGAL_VALUE  # outside the RG6 register ranges (assumption: exception)
        control = written.get(REG_CONTROL)
        if control not in (None, 0, CONTROL_GRIP, CONTROL_STOP, CONTROL_GRIP_WITH_OFFSET):
            return ExcCodes.ILLEGAL_VALUE
        if REG_SET_FINGERTIP_OFFSET in written:
            self.model.set_fingertip_offset(to_s16(written[REG_SET_FINGERTIP_OFFSET]) / 10.0)
        if control == CONTROL_STOP:
            self.model.stop()
        elif control in (CONTROL_GRIP, CONTROL_GRIP_WITH_OFFSET):
            width_raw = written.get(REG_TARGET_WIDTH, registers[REG_TARGET_WIDTH - start])
            accepted = self.model.grip(width_raw / 10.0, with_offset=control == CONTROL_GRIP_WITH_OFFSET)
            log.debug("grip to %.1f mm (control %d): %s", width_raw / 10, control, accepted)
        return None
