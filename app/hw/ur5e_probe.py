"""Pre-flight checks for a UR controller with plain sockets and short timeouts, and the UR status names.

``ur_rtde``'s constructors wait without a timeout for a peer that accepts but never answers, and hold the
GIL while they do, so nothing in the process could even report it. These probes run first: each port must
accept within the timeout, RTDE must answer a protocol request, and the dashboard must say the robot is in
remote control, powered, brakes released and not safety-stopped. Every failure names the address.
"""

from __future__ import annotations

import socket
import struct

from app.errors import HardwareError

RTDE_PORT, DASHBOARD_PORT, SCRIPT_PORT = 30004, 29999, 30003
PORT_NAMES = {RTDE_PORT: "RTDE", DASHBOARD_PORT: "dashboard", SCRIPT_PORT: "script"}

ROBOT_MODE_NAMES = {
    -1: "NO_CONTROLLER",
    0: "DISCONNECTED",
    1: "CONFIRM_SAFETY",
    2: "BOOTING",
    3: "POWER_OFF",
    4: "POWER_ON",
    5: "IDLE",
    6: "BACKDRIVE",
    7: "RUNNING",
    8: "UPDATING_FIRMWARE",
}
RUNTIME_STATE_NAMES = {0: "STOPPING", 1: "STOPPED", 2: "PLAYING", 3: "PAUSING", 4: "PAUSED", 5: "RESUMING"}
RUNTIME_PLAYING = 2
ROBOT_RUNNING = 7

# safety_status_bits, most severe first: (bit mask, name reported in ArmState.safety_status)
SAFETY_BITS = (
    ((1 << 5) | (1 << 6) | (1 << 7), "EMERGENCY_STOP"),
    (1 << 9, "FAULT"),
    (1 << 8, "VIOLATION"),
    (1 << 2, "PROTECTIVE_STOP"),
    (1 << 4, "SAFEGUARD_STOP"),
    (1 << 3, "RECOVERY"),
    (1 << 1, "REDUCED"),
    (1 << 0, "NORMAL"),
)
MOTION_SAFETY_STATES = ("NORMAL", "REDUCED")


def safety_status_name(bits: int) -> str:
    for mask, name in SAFETY_BITS:
        if bits & mask:
            return name
    return "UNKNOWN"


def _connect(host: str, port: int, timeout_s: float) -> socket.socket:
    try:
        return socket.create_connection((host, port), timeout=timeout_s)
    except TimeoutError as exc:
        raise HardwareError(
            f"UR5e at {host} is unreachable: its {PORT_NAMES[port]} port {port} did not answer within "
            f"{timeout_s:.1f} s; check that the robot is powered on and cabled, and that [arm] host in the "
            f"profile is its IP"
        ) from exc
    except OSError as exc:
        raise HardwareError(
            f"UR5e at {host} is unreachable on its {PORT_NAMES[port]} port {port} ({exc.strerror or exc}); "
            f"check the robot is powered on and booted, the cable, and that [arm] host in the profile "
            f"is its IP"
        ) from exc


def probe_rtde(host: str, timeout_s: float) -> None:
    """Connect to 30004 and ask for protocol version 2: a UR controller answers within milliseconds."""
    with _connect(host, RTDE_PORT, timeout_s) as sock:
        sock.sendall(struct.pack(">HBH", 5, ord("V"), 2))
        try:
            reply = sock.recv(4)
        except (TimeoutError, OSError) as exc:
            raise HardwareError(
                f"{host}:{RTDE_PORT} accepts connections but did not answer an RTDE request within "
                f"{timeout_s:.1f} s: it is not a responsive UR controller; check the IP and the controller"
            ) from exc
        if len(reply) < 4 or reply[2] != ord("V") or reply[3] != 1:
            raise HardwareError(
                f"{host}:{RTDE_PORT} answered {reply!r}, not RTDE protocol 2: is this a UR e-Series?"
            )


def _ask(reader, sock: socket.socket, command: str) -> str:
    sock.sendall((command + "\n").encode())
    return reader.readline().strip()


def probe_dashboard(host: str, timeout_s: float) -> dict[str, str]:
    """Remote control, robot mode and safety status from the dashboard; HardwareError naming what to do."""
    with _connect(host, DASHBOARD_PORT, timeout_s) as sock:
        reader = sock.makefile("r", encoding="utf-8", errors="replace")
        try:
            reader.readline()  # welcome line
            answers = {
                q: _ask(reader, sock, q) for q in ("is in remote control", "robotmode", "safetystatus")
            }
            _ask(reader, sock, "quit")
        except (TimeoutError, OSError) as exc:
            raise HardwareError(
                f"the dashboard server of {host} (port {DASHBOARD_PORT}) did not answer within "
                f"{timeout_s:.1f} s; restart the controller or check the IP"
            ) from exc
    if answers["is in remote control"].lower().startswith("false"):
        raise HardwareError(
            f"UR5e at {host} is not in remote control: on the teach pendant switch to Remote Control "
            f"(the icon at the top right), then connect again"
        )
    mode = answers["robotmode"].split(":")[-1].strip()
    if mode and mode != "RUNNING":
        raise HardwareError(
            f"UR5e at {host} is in robot mode {mode}: power it on and release the brakes on the teach "
            f"pendant (robot mode must be RUNNING), then connect again"
        )
    safety = answers["safetystatus"].split(":")[-1].strip()
    if safety and safety not in MOTION_SAFETY_STATES:
        raise HardwareError(
            f"UR5e at {host} reports safety status {safety}: inspect the cell, clear it on the teach pendant "
            f"(unlock the protective stop / release the emergency stop), then connect again"
        )
    return answers


def probe_controller(host: str, timeout_s: float) -> dict[str, str]:
    """All pre-flight checks; returns the dashboard answers."""
    probe_rtde(host, timeout_s)
    _connect(host, SCRIPT_PORT, timeout_s).close()
    return probe_dashboard(host, timeout_s)


def unlock_protective_stop(host: str, timeout_s: float) -> str:
    """Ask the dashboard to unlock a protective stop; returns its answer, or raises HardwareError with
    what to do (UR refuses within 5 s of the stop; the operator must have inspected the cause)."""
    with _connect(host, DASHBOARD_PORT, timeout_s) as sock:
        reader = sock.makefile("r", encoding="utf-8", errors="replace")
        try:
            reader.readline()  # welcome line
            answer = _ask(reader, sock, "unlock protective stop")
            if answer.lower().startswith("protective stop releasing"):
                _ask(reader, sock, "close safety popup")
            _ask(reader, sock, "quit")
        except (TimeoutError, OSError) as exc:
            raise HardwareError(
                f"the dashboard server of {host} did not answer the unlock within {timeout_s:.1f} s"
            ) from exc
    if not answer.lower().startswith("protective stop releasing"):
        raise HardwareError(f"the controller did not unlock the protective stop: {answer}")
    return answer
