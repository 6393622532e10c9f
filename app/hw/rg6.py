"""OnRobot RG6 driver over Modbus TCP (the Compute Box), with pymodbus's synchronous client.

The constructor only stores the profile; ``connect()`` opens the single Modbus connection the Compute Box
allows and checks the product code. Widths cross the boundary between the fingertips (register 275 and
control 16, grip with fingertip offset), in mm and N.

A move follows the pattern the notes give for the busy race (docs: rg6_modbus.md section 6): write force,
width and control in one request (stop first if busy), wait for busy to rise or the width to change,
then wait for busy to fall, polling the status block; a timeout is a HardwareError, never a silent return.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

from pymodbus.client import ModbusTcpClient
from pymodbus.exceptions import ModbusException

from app.config.schema import GripperConfig
from app.errors import HardwareError
from app.hw import rg6_registers as regs
from app.hw.contracts import GripperState
from app.hw.rg6_registers import RG6Status

log = logging.getLogger(__name__)

POLL_PERIOD_S = 0.005  # between status reads while waiting; a read itself takes about a millisecond
START_WINDOW_S = 0.3  # busy must rise (or the fingers move) this soon after a command
MOVED_MM = 0.5  # a width change that proves the motion started even if busy was never seen
AT_TARGET_MM = 1.0  # a command this close to the current width may finish before a poll sees it


@dataclass(frozen=True)
class RG6Info:
    product: str
    firmware: str
    serial: str


class RG6Gripper:
    """``app.hw.contracts.Gripper`` for a real RG6 (or the emulator) behind a Compute Box."""

    def __init__(self, gripper_cfg: GripperConfig, *, request_timeout_s: float = 1.0) -> None:
        self.cfg = gripper_cfg
        self.max_width_mm = min(gripper_cfg.max_width_mm, regs.RG6_WIDTH_RANGE_MM[1])
        self.max_force_n = min(gripper_cfg.max_force_n, regs.RG6_FORCE_RANGE_N[1])
        self.request_timeout_s = request_timeout_s
        self.info: RG6Info | None = None
        self._client: ModbusTcpClient | None = None
        self._lock = threading.Lock()  # one transaction at a time: the UI and control may both read
        self._target_force_n = 0.0

    @property
    def endpoint(self) -> str:
        return f"{self.cfg.host}:{self.cfg.port} unit {self.cfg.unit_id}"

    # --- connection -------------------------------------------------------------------------------------

    def connect(self) -> RG6Info:
        """Open the connection and check that an RG6 answers; HardwareError otherwise."""
        self._client = ModbusTcpClient(
            self.cfg.host, port=self.cfg.port, timeout=self.request_timeout_s, retries=0
        )
        if not self._client.connect():
            self._client = None
            raise HardwareError(
                f"cannot reach the RG6 Compute Box at {self.endpoint}: connection failed. Check the cable "
                f"and the box IP (factory 192.168.1.1, port 502), and that no other Modbus client holds "
                f"its single connection"
            )
        try:
            self.info = self._identify()
        except HardwareError:
            self.close()
            raise
        log.info("connected to %s at %s (firmware %s)", self.info.product, self.endpoint, self.info.firmware)
        return self.info

    def _identify(self) -> RG6Info:
        code = self._read(regs.REG_PRODUCT_CODE, 1, "reading the product code")[0]
        if code != regs.PRODUCT_CODE_RG6:
            name = regs.PRODUCT_CODES.get(code, "an unknown tool")
            raise HardwareError(
                f"the tool at {self.endpoint} reports product code 0x{code:02X} ({name}), not an RG6 "
                f"(0x21): this driver only drives an RG6; mount an RG6 or check gripper.unit_id"
            )
        firmware = self._read(regs.REG_FIRMWARE, 2, "reading the firmware version")
        serial = self._read(regs.REG_SERIAL, regs.SERIAL_COUNT, "reading the serial number")
        version = f"{firmware[0] >> 8}.{firmware[0] & 0xFF}.{firmware[1]}"
        return RG6Info(product="RG6", firmware=version, serial=regs.decode_serial(serial))

    def close(self) -> None:
        with self._lock:
            if self._client is not None:
                self._client.close()
                self._client = None

    # --- reads ------------------------------------------------------------------------------------------

    def read_status(self) -> RG6Status:
        block = self._read(regs.REG_STATUS_BLOCK, regs.STATUS_BLOCK_COUNT, "reading the status")
        return regs.parse_status_block(block, time.monotonic())

    def read_state(self) -> GripperState:
        return self._to_state(self.read_status())

    def _to_state(self, status: RG6Status) -> GripperState:
        return GripperState(
            timestamp_s=status.timestamp_s,
            width_mm=status.width_with_offset_mm,
            busy=status.busy,
            grip_detected=status.grip_detected,
            safety_error=status.motion_blocked,
            target_force_n=self._target_force_n,
        )

    # --- commands ---------------------------------------------------------------------------------------

    def move(self, width_mm: float, force_n: float, wait: bool = True) -> GripperState:
        """Move to ``width_mm`` between the fingertips with at most ``force_n``; see the module doc."""
        regs.check_command(width_mm, force_n, self.max_width_mm, self.max_force_n)
        before = self.read_status()
        if before.motion_blocked:
            raise HardwareError(
                f"the RG6 at {self.endpoint} refuses motion: {before.describe_fault()}. Release the "
                f"safety switches, then power-cycle the tool (Compute Box tool power reset)"
            )
        if before.busy:
            before = self._stop_and_settle()
        command = [regs.tenths(force_n), regs.tenths(width_mm), regs.CONTROL_GRIP_WITH_OFFSET]
        self._write(regs.REG_TARGET_FORCE, command, f"commanding {width_mm:.1f} mm at {force_n:.0f} N")
        self._target_force_n = float(force_n)
        if not wait:
            return self.read_state()
        self._wait_started(before, width_mm)
        return self._to_state(self._wait_idle(width_mm))

    def stop(self) -> None:
        self._write(regs.REG_CONTROL, [regs.CONTROL_STOP], "sending stop")

    def set_fingertip_offset(self, offset_mm: float) -> None:
        """Fingertip offset per finger (register 1031); positive closes less far."""
        self._write(regs.REG_SET_FINGERTIP_OFFSET, [regs.u16(regs.tenths(offset_mm))], "setting the offset")

    def _stop_and_settle(self) -> RG6Status:
        self.stop()
        deadline = time.monotonic() + START_WINDOW_S
        while True:
            status = self.read_status()
            if not status.busy:
                return status
            if time.monotonic() > deadline:
                raise HardwareError(
                    f"the RG6 at {self.endpoint} stayed busy {START_WINDOW_S} s after a stop: "
                    f"check the gripper in the Compute Box web client"
                )
            time.sleep(POLL_PERIOD_S)

    def _wait_started(self, before: RG6Status, width_mm: float) -> None:
        """Busy reads 0 for a moment after the command: wait for it to rise or the fingers to move."""
        deadline = time.monotonic() + START_WINDOW_S
        while time.monotonic() < deadline:
            status = self.read_status()
            moved = abs(status.width_with_offset_mm - before.width_with_offset_mm) > MOVED_MM
            if status.busy or moved:
                return
            time.sleep(POLL_PERIOD_S)
        status = self.read_status()
        if abs(status.width_with_offset_mm - width_mm) <= AT_TARGET_MM or status.grip_detected:
            return  # nothing (left) to do: already at the target or holding the object
        raise HardwareError(
            f"the RG6 at {self.endpoint} did not start moving within {START_WINDOW_S} s of the command "
            f"(width stays {status.width_with_offset_mm:.1f} mm, target {width_mm:.1f} mm, status "
            f"0x{status.status_bits:02X}): check for a safety stop or another client on the Compute Box"
        )

    def _wait_idle(self, width_mm: float) -> RG6Status:
        deadline = time.monotonic() + self.cfg.timeout_s
        while True:
            status = self.read_status()
            if not status.busy:
                return status
            if time.monotonic() > deadline:
                break
            time.sleep(POLL_PERIOD_S)
        self.stop()
        raise HardwareError(
            f"the RG6 at {self.endpoint} was still busy {self.cfg.timeout_s} s after the command to "
            f"{width_mm:.1f} mm (width {status.width_with_offset_mm:.1f} mm); it was stopped. Check for "
            f"an obstruction, or raise gripper.timeout_s if the move is legitimately long"
        )

    # --- transport --------------------------------------------------------------------------------------

    def _require_client(self) -> ModbusTcpClient:
        if self._client is None:
            raise HardwareError(f"the RG6 at {self.endpoint} is not connected: call connect() first")
        return self._client

    def _read(self, address: int, count: int, what: str) -> list[int]:
        with self._lock:
            client = self._require_client()
            try:
                response = client.read_holding_registers(address, count=count, device_id=self.cfg.unit_id)
            except ModbusException as exc:
                raise self._no_answer(client, what, exc) from exc
            self._check_response(response, what)
            return list(response.registers)

    def _write(self, address: int, values: list[int], what: str) -> None:
        with self._lock:
            client = self._require_client()
            try:
                response = client.write_registers(address, values, device_id=self.cfg.unit_id)
            except ModbusException as exc:
                raise self._no_answer(client, what, exc) from exc
            self._check_response(response, what)

    def _no_answer(self, client: ModbusTcpClient, what: str, exc: Exception) -> HardwareError:
        client.close()  # a late reply must not be taken for the next request's; reconnect on next use
        return HardwareError(
            f"no answer from the RG6 at {self.endpoint} within {self.request_timeout_s} s while {what} "
            f"({exc}): check that the Compute Box is powered and reachable and the unit id is right"
        )

    def _check_response(self, response, what: str) -> None:
        if response.isError():
            code = getattr(response, "exception_code", None)
            hint = _EXCEPTION_HINTS.get(code) if isinstance(code, int) else None
            raise HardwareError(
                f"the RG6 at {self.endpoint} answered Modbus exception {code} while {what}: "
                f"{hint or 'check the unit id and the register map'}"
            )


_EXCEPTION_HINTS = {
    1: "the function is not supported (only holding registers exist)",
    2: "the register address is not valid for this tool",
    3: "the value is outside the register's range",
    11: "no tool answers at that unit id (a tool on a quick changer is 65)",
}
