"""Shared memory between the servo process and its parent: two float64 blocks, each under a seqlock.

One writer per block (the parent writes commands, the child writes states); a reader copies the block
and retries while the writer was inside it (odd sequence number, or it changed during the copy). No
lock is ever held across processes, so a killed parent can never block the child's cycle.
"""

from __future__ import annotations

from multiprocessing import shared_memory

import numpy as np

from app.hw import ur5e_probe as probe
from app.hw.contracts import ArmState
from app.hw.seqlock import SeqBlock, Values

# command block (parent -> child)
C_SEQ, C_MODE, C_STOPS, C_HEARTBEAT, C_TARGET_SEQ = 0, 1, 2, 3, 4
C_POSE, C_VEL = slice(5, 11), slice(11, 17)
COMMAND_SIZE = 17
# modes the parent asks for
IDLE, STREAM, BRAKE = 0.0, 1.0, 2.0

# state block (child -> parent)
S_SEQ, S_CYCLE, S_TIME = 0, 1, 2
S_POSE, S_JOINTS, S_SPEED = slice(3, 9), slice(9, 15), slice(15, 21)
S_ROBOT_MODE, S_SAFETY, S_PROGRAM, S_CONNECTED = 21, 22, 23, 24
S_FAULTS, S_STREAMING, S_STOPS_DONE, S_STOP_CYCLE = 25, 26, 27, 28
S_LATE_1MS, S_LATE_5MS, S_MAX_LATE, S_REALTIME = 29, 30, 31, 32
S_BRAKES, S_READY = 33, 34
S_BEGUN = 35  # the cycle under way, written as it starts (before it reads the command block)
# the last HISTORY published states (a ring), so that a parent that read late still sees every cycle's
# state in order (the collection labels frames by interpolating between them)
STATE_FIELDS = slice(S_TIME, S_CONNECTED + 1)  # one state: time .. connected
ENTRY = S_CONNECTED + 1 - S_TIME
S_HISTORY_COUNT, S_HISTORY = 36, 37
HISTORY = 64  # 128 ms at 500 Hz
STATE_SIZE = S_HISTORY + HISTORY * ENTRY
FAULT_TEXT_BYTES = 1024

# every name the drivers report (twin and UR), as codes; an unknown name crosses as "UNKNOWN"
ROBOT_MODES = ("UNKNOWN", *probe.ROBOT_MODE_NAMES.values(), "RUNNING")
SAFETY_STATUSES = ("UNKNOWN", *(name for _, name in probe.SAFETY_BITS))


def code_of(name: str, names: tuple[str, ...]) -> float:
    return float(names.index(name)) if name in names else 0.0


def name_of(code: float, names: tuple[str, ...]) -> str:
    i = int(code)
    return names[i] if 0 <= i < len(names) else "UNKNOWN"


class ServoMemory:
    """The two blocks and the fault text in one ``SharedMemory`` segment."""

    def __init__(self, name: str | None = None) -> None:
        size = 8 * (COMMAND_SIZE + STATE_SIZE) + FAULT_TEXT_BYTES
        self.shm = shared_memory.SharedMemory(name=name, create=name is None, size=size)
        self.owner = name is None
        buf = self.shm.buf
        self.command = SeqBlock(np.ndarray((COMMAND_SIZE,), np.float64, buf, 0))
        self.state = SeqBlock(np.ndarray((STATE_SIZE,), np.float64, buf, 8 * COMMAND_SIZE))
        self._text = np.ndarray((FAULT_TEXT_BYTES,), np.uint8, buf, 8 * (COMMAND_SIZE + STATE_SIZE))
        if self.owner:
            self.command.a[:] = 0.0
            self.state.a[:] = 0.0

    @property
    def name(self) -> str:
        return self.shm.name

    def set_fault_text(self, text: str) -> None:
        data = text.encode("utf-8", "replace")[: FAULT_TEXT_BYTES - 1]
        self._text[:] = 0
        self._text[: len(data)] = np.frombuffer(data, np.uint8)

    def fault_text(self) -> str:
        raw = bytes(self._text)
        return raw.split(b"\0", 1)[0].decode("utf-8", "replace")

    def close(self) -> None:
        # the numpy views hold the buffer: drop them before closing the segment
        del self.command, self.state, self._text
        self.shm.close()
        if self.owner:
            self.shm.unlink()


def state_values(state: ArmState) -> Values:
    return [
        (S_TIME, state.timestamp_s),
        (S_POSE, state.tcp_pose_in_base),
        (S_JOINTS, state.joints_rad),
        (S_SPEED, state.tcp_speed_in_base),
        (S_ROBOT_MODE, code_of(state.robot_mode, ROBOT_MODES)),
        (S_SAFETY, code_of(state.safety_status, SAFETY_STATUSES)),
        (S_PROGRAM, float(state.program_running)),
        (S_CONNECTED, float(state.connected)),
    ]


def history_values(block_count: float, values: Values) -> Values:
    """The ring entry for ``values`` (a published state), written in the same seqlock write."""
    entry = np.zeros(ENTRY)
    for key, value in values:
        if isinstance(key, int) and STATE_FIELDS.start <= key < STATE_FIELDS.stop:
            entry[key - S_TIME] = value
        elif isinstance(key, slice) and STATE_FIELDS.start <= key.start < STATE_FIELDS.stop:
            entry[key.start - S_TIME : key.stop - S_TIME] = value
    start = S_HISTORY + (int(block_count) % HISTORY) * ENTRY
    return [(slice(start, start + ENTRY), entry), (S_HISTORY_COUNT, block_count + 1.0)]


def history_states(block: np.ndarray, after_s: float, before_s: float) -> list[ArmState]:
    """The ring's states with ``after_s < timestamp < before_s``, oldest first."""
    entries = block[S_HISTORY:].reshape(HISTORY, ENTRY)
    times = entries[:, 0]
    picked = np.flatnonzero((times > after_s) & (times < before_s))
    states = []
    for i in picked[np.argsort(times[picked])]:
        one = np.zeros(STATE_SIZE)
        one[STATE_FIELDS] = entries[i]
        states.append(state_of(one))
    return states


def state_of(block: np.ndarray) -> ArmState:
    return ArmState(
        timestamp_s=float(block[S_TIME]),
        tcp_pose_in_base=block[S_POSE],
        joints_rad=block[S_JOINTS],
        tcp_speed_in_base=block[S_SPEED],
        robot_mode=name_of(block[S_ROBOT_MODE], ROBOT_MODES),
        safety_status=name_of(block[S_SAFETY], SAFETY_STATUSES),
        program_running=bool(block[S_PROGRAM]),
        connected=bool(block[S_CONNECTED]),
    )
