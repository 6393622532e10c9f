"""The dashboard server (port 29999): a welcome line, then one reply line per command line.

Replies follow the e-Series dashboard's wording where ur_rtde checks them (``Stopped``, ``Protective stop
releasing``, a ``d.d.d.d`` version, a numeric serial, ``true`` for remote control).
"""

from __future__ import annotations

import logging
import socket
import threading

from app.sim.emulators.ur_controller import (
    POLYSCOPE_VERSION,
    ROBOT_MODES,
    RUNTIME_PLAYING,
    SAFETY_MODES,
    SERIAL_NUMBER,
)

log = logging.getLogger(__name__)

WELCOME = "Connected: Universal Robots Dashboard Server"


def _program_state(ctrl) -> str:
    name = getattr(ctrl.program, "name", None) or "<unnamed>"
    return f"{'PLAYING' if ctrl.runtime_state == RUNTIME_PLAYING else 'STOPPED'} {name}"


def _play(ctrl) -> str:
    if ctrl.last_program is None:
        return "Failed to execute: play"
    ctrl.load_program(ctrl.last_program.fresh())
    return "Starting program" if ctrl.program is not None else "Failed to execute: play"


def _stop(ctrl) -> str:
    ctrl.stop_program("dashboard stop")
    return "Stopped"  # ur_rtde sends stop when nothing runs too, and requires exactly this reply


def dashboard_reply(ctrl, line: str) -> str:
    """The reply to one dashboard command (without the newline)."""
    command = line.strip()
    lowered = command.lower()
    simple = {
        "polyscopeversion": lambda: POLYSCOPE_VERSION,
        "get serial number": lambda: SERIAL_NUMBER,
        "get robot model": lambda: "UR5",
        "is in remote control": lambda: "true" if ctrl.remote_control else "false",
        "running": lambda: f"Program running: {'true' if ctrl.runtime_state == RUNTIME_PLAYING else 'false'}",
        "robotmode": lambda: f"Robotmode: {ROBOT_MODES.get(ctrl.robot_mode, ctrl.robot_mode)}",
        "safetystatus": lambda: f"Safetystatus: {SAFETY_MODES.get(ctrl.safety_mode, ctrl.safety_mode)}",
        "safetymode": lambda: f"Safetymode: {SAFETY_MODES.get(ctrl.safety_mode, ctrl.safety_mode)}",
        "programstate": lambda: _program_state(ctrl),
        "stop": lambda: _stop(ctrl),
        "play": lambda: _play(ctrl),
        "pause": lambda: "Pausing program",
        "unlock protective stop": ctrl.unlock_protective_stop,
        "power on": lambda: (ctrl.set_power(True), "Powering on")[1],
        "power off": lambda: (ctrl.set_power(False), "Powering off")[1],
        "brake release": lambda: (ctrl.release_brakes(), "Brake releasing")[1],
        "close popup": lambda: "closing popup",
        "close safety popup": lambda: "closing safety popup",
        "get loaded program": lambda: "No program loaded",
        "isprogramsaved": lambda: "false <unnamed>",
        "restart safety": lambda: (ctrl.emergency_stop(False), "Restarting safety")[1],
    }
    with ctrl.lock:
        if lowered in simple:
            return simple[lowered]()
        if lowered.startswith("load "):
            return f"Loading program: {command[5:].strip()}"
        if lowered.startswith("addtolog"):
            return "Added log message"
        if lowered.startswith("popup"):
            return "showing popup"
    return f"could not understand: '{command}'"


def serve_dashboard(listener: socket.socket, ctrl, stop: threading.Event) -> None:
    while not stop.is_set():
        try:
            conn, _ = listener.accept()
        except OSError:
            return
        threading.Thread(target=_session, args=(conn, ctrl), daemon=True, name="ur-dashboard").start()


def _session(conn: socket.socket, ctrl) -> None:
    with conn:
        try:
            conn.sendall((WELCOME + "\n").encode())
            reader = conn.makefile("r", encoding="utf-8", errors="replace", newline="\n")
            for line in reader:
                if line.strip().lower() == "quit":
                    conn.sendall(b"Disconnected\n")
                    return
                reply = dashboard_reply(ctrl, line)
                log.debug("dashboard %r -> %r", line.strip(), reply)
                conn.sendall((reply + "\n").encode())
        except OSError as exc:
            log.debug("dashboard connection closed: %s", exc)
