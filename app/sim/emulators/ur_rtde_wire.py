"""RTDE protocol version 2 framing (port 30004): message headers, the field type table, recipes.

Every message is ``uint16 size`` (header included) + ``uint8 type`` + payload, big-endian. A recipe is an
ordered list of field names; its packed layout comes from the RTDE guide's type of each name, which is
also what the client uses to decode (it never reads back the type names we return).
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

MSG_PROTOCOL_VERSION = ord("V")
MSG_CONTROLLER_VERSION = ord("v")
MSG_SETUP_OUTPUTS = ord("O")
MSG_SETUP_INPUTS = ord("I")
MSG_START = ord("S")
MSG_PAUSE = ord("P")
MSG_DATA = ord("U")
MSG_TEXT = ord("M")

HEADER = struct.Struct(">HB")

# RTDE type name -> struct code (a vector is several items of one code).
TYPE_CODES = {
    "BOOL": "?",
    "UINT8": "B",
    "INT32": "i",
    "UINT32": "I",
    "UINT64": "Q",
    "DOUBLE": "d",
    "VECTOR3D": "3d",
    "VECTOR6D": "6d",
    "VECTOR6INT32": "6i",
}
TYPE_ITEMS = {"VECTOR3D": 3, "VECTOR6D": 6, "VECTOR6INT32": 6}

_OUTPUT_TYPES = {
    "DOUBLE": (
        "timestamp actual_execution_time speed_scaling target_speed_fraction actual_momentum "
        "actual_main_voltage actual_robot_voltage actual_robot_current standard_analog_input0 "
        "standard_analog_input1 standard_analog_output0 standard_analog_output1 payload "
        "tool_analog_input0 tool_analog_input1 tool_output_voltage tool_output_current tool_temperature "
        "speed_scaling_combined"
    ),
    "VECTOR6D": (
        "target_q target_qd target_qdd target_current target_moment actual_q actual_qd actual_current "
        "joint_control_output actual_TCP_pose actual_TCP_speed actual_TCP_force target_TCP_pose "
        "target_TCP_speed joint_temperatures actual_joint_voltage ft_raw_wrench payload_inertia "
        "actual_current_as_torque"
    ),
    "VECTOR3D": "actual_tool_accelerometer payload_cog elbow_position elbow_velocity",
    "INT32": "robot_mode safety_mode tool_mode",
    "VECTOR6INT32": "joint_mode",
    "UINT32": "runtime_state robot_status_bits safety_status_bits analog_io_types tool_analog_input_types "
    "output_bit_registers0_to_31 output_bit_registers32_to_63",
    "UINT64": "actual_digital_input_bits actual_digital_output_bits",
}

_INPUT_TYPES = {
    "UINT8": (
        "standard_digital_output_mask standard_digital_output configurable_digital_output_mask "
        "configurable_digital_output tool_digital_output_mask tool_digital_output "
        "standard_analog_output_mask standard_analog_output_type"
    ),
    "UINT32": "speed_slider_mask input_bit_registers0_to_31 input_bit_registers32_to_63",
    "DOUBLE": "speed_slider_fraction standard_analog_output_0 standard_analog_output_1",
    "VECTOR6D": "external_force_torque",
}

_REGISTER = re.compile(r"^(input|output)_(int|double|bit)_register_(\d+)$")
_REGISTER_TYPES = {"int": "INT32", "double": "DOUBLE", "bit": "BOOL"}
REGISTER_COUNT = 48  # 0-23 lower range, 24-47 upper range (the bit registers are 64..127)


def _table(spec: dict[str, str]) -> dict[str, str]:
    return {name: rtde_type for rtde_type, names in spec.items() for name in names.split()}


OUTPUT_FIELD_TYPES = _table(_OUTPUT_TYPES)
INPUT_FIELD_TYPES = _table(_INPUT_TYPES)


def field_type(name: str, direction: str) -> str | None:
    """RTDE type of a field in ``direction`` ("output" or "input"), or None when the controller has none."""
    match = _REGISTER.match(name)
    if match:
        reg_dir, kind, index = match.group(1), match.group(2), int(match.group(3))
        valid = 64 <= index <= 127 if kind == "bit" else 0 <= index < REGISTER_COUNT
        # output registers can be read on either side; input registers are inputs (and also readable)
        if not valid or (direction == "input" and reg_dir == "output"):
            return None
        return _REGISTER_TYPES[kind]
    if direction == "input":
        return INPUT_FIELD_TYPES.get(name)
    return OUTPUT_FIELD_TYPES.get(name) or INPUT_FIELD_TYPES.get(name)


@dataclass(frozen=True)
class Recipe:
    """An ordered field list with its packed layout (only valid when every name has a type)."""

    recipe_id: int
    names: tuple[str, ...]
    types: tuple[str, ...]

    @property
    def valid(self) -> bool:
        return all(t in TYPE_CODES for t in self.types)

    @cached_property
    def layout(self) -> struct.Struct:
        return struct.Struct(">" + "".join(TYPE_CODES[t] for t in self.types))

    def type_list(self) -> bytes:
        return ",".join(self.types).encode("ascii")


def parse_names(payload: bytes) -> list[str]:
    """Comma-joined ASCII names; the client ends the list with a comma (an empty last name)."""
    return [n.strip() for n in payload.decode("ascii", errors="replace").split(",") if n.strip()]


def pack_message(msg_type: int, payload: bytes = b"") -> bytes:
    return HEADER.pack(HEADER.size + len(payload), msg_type) + payload


class Readable(Protocol):
    """What the framing reads from: a socket, or the server's socket wrapper."""

    def recv(self, count: int, /) -> bytes: ...


def recv_exact(sock: Readable, count: int) -> bytes:
    """Read exactly ``count`` bytes; ConnectionError when the peer closes first."""
    chunks, remaining = [], count
    while remaining:
        chunk = sock.recv(remaining)
        if not chunk:
            raise ConnectionError("peer closed the connection")
        chunks.append(chunk)
        remaining -= len(chunk)
    return b"".join(chunks)


def read_message(sock: Readable) -> tuple[int, bytes]:
    size, msg_type = HEADER.unpack(recv_exact(sock, HEADER.size))
    if size < HEADER.size:
        raise ConnectionError(f"malformed RTDE header: size {size} is smaller than the header")
    return msg_type, recv_exact(sock, size - HEADER.size)


def flatten(values: list) -> list:
    """Scalars stay, vectors are spliced in (the packed layout has one item per vector element)."""
    out: list = []
    for v in values:
        if isinstance(v, list | tuple):
            out.extend(v)
        else:
            out.append(v)
    return out


def decode_inputs(recipe: Recipe, body: bytes) -> dict[str, object]:
    """Decode one input package leniently: short bodies are zero-padded, extra bytes ignored."""
    layout = recipe.layout
    if len(body) < layout.size:
        body = body + bytes(layout.size - len(body))
    items = list(layout.unpack_from(body))
    values: dict[str, object] = {}
    for name, rtde_type in zip(recipe.names, recipe.types, strict=True):
        count = TYPE_ITEMS.get(rtde_type, 1)
        chunk, items = items[:count], items[count:]
        values[name] = list(chunk) if count > 1 else chunk[0]
    return values
