"""Why the UR5e driver stopped motion: a ``Fault`` is a kind (what the driver tells apart) and the message.

The driver latches one ``Fault`` until ``reconnect()``; the advice it raises with is chosen by the kind.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class FaultKind(StrEnum):
    CONNECTION_LOST = "connection_lost"  # an RTDE interface dropped, or a write failed after ur_rtde retried
    STALE_STATE = "stale_state"  # the state stream stopped advancing (the link or the controller stalled)
    PROTECTIVE_STOP = "protective_stop"
    EMERGENCY_STOP = "emergency_stop"
    SAFEGUARD_STOP = "safeguard_stop"
    SAFETY_FAULT = (
        "safety_fault"  # another safety status that forbids motion: FAULT, VIOLATION, RECOVERY, ...
    )
    PROGRAM_STOPPED = "program_stopped"  # the control program is no longer running
    NOT_RUNNING = "not_running"  # the robot mode left RUNNING
    REFUSED = "refused"  # the controller refused a command and its state shows no reason
    TIMEOUT = "timeout"  # a bounded command got no answer in time


@dataclass(frozen=True)
class Fault:
    kind: FaultKind
    message: str

    def __str__(self) -> str:
        return self.message

    @property
    def advice(self) -> str:
        """What to do about it (lower case, ends with reconnect())."""
        return ADVICE.get(self.kind, DEFAULT_ADVICE)


_SAFETY_STOP_KINDS = {
    "PROTECTIVE_STOP": FaultKind.PROTECTIVE_STOP,
    "EMERGENCY_STOP": FaultKind.EMERGENCY_STOP,
    "SAFEGUARD_STOP": FaultKind.SAFEGUARD_STOP,
}


def safety_fault_kind(safety_status: str) -> FaultKind:
    """The kind for a safety status (``ur5e_probe.safety_status_name``) in which the robot takes no motion."""
    return _SAFETY_STOP_KINDS.get(safety_status, FaultKind.SAFETY_FAULT)


_NETWORK = "check the network and the controller, then reconnect()"
_CLEAR_STOP = "inspect the cell and clear the stop on the pendant, then reconnect()"
ADVICE = {
    FaultKind.CONNECTION_LOST: "check the robot and the cable, then reconnect()",
    FaultKind.STALE_STATE: _NETWORK,
    # The two below had this hint under the substring table this one replaced ("runtime state" and "the robot
    # state shows no reason" matched its "state" key); kept so the raised text stays the same.
    FaultKind.PROGRAM_STOPPED: _NETWORK,
    FaultKind.REFUSED: _NETWORK,
    FaultKind.PROTECTIVE_STOP: _CLEAR_STOP,
    FaultKind.EMERGENCY_STOP: _CLEAR_STOP,
    FaultKind.SAFEGUARD_STOP: _CLEAR_STOP,
}
DEFAULT_ADVICE = "then reconnect()"  # SAFETY_FAULT, NOT_RUNNING, TIMEOUT
