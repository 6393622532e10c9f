"""Run the UR controller emulator as its own process: ``python -m app.sim.emulators.ur_main --host 127.0.0.2``
(or ``python -m app emulate ur``). It serves RTDE on 30004, the dashboard on 29999 and the script port
on 30003, bound to one loopback address only, so several emulators run side by side on 127.0.0.2, .3, ...

Once listening it writes one JSON line to stdout: ``{"event": "listening", "host": ..., "ports": ...}``.
It exits when stdin closes or its parent process dies, so a test run never leaves one behind.
With the twin backend it also serves the wrist camera as MJPEG over HTTP on ``--camera-port`` (8081) of
the same address (``http://HOST:8081/wrist.mjpg``, in the listening line's ``camera``), rendered from the
twin's scene; a real-cell profile reads it with ``camera.source = "url"``.
Fault switches are lines on stdin, each answered by one JSON line on stdout:
``protective_stop``, ``emergency_stop on|off``, ``stop_program``, ``freeze <ms>`` (no data packages for that
long), ``remote_control on|off``, ``place <6 joints, rad>``, ``camera on|off`` (pause the stream), ``state``,
``quit``.
A dropped connection is emulated by killing the process: dropping the sockets of a live controller makes
ur_rtde's automatic reconnect loop and deadlock its caller, which a real controller never provokes.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import logging
import os
import socket
import sys
import threading
import time
from collections.abc import Callable

import numpy as np

from app.config.loader import load_profile
from app.config.schema import Profile
from app.errors import AppError, ConfigError
from app.sim.emulators.camera_twin import DEFAULT_CAMERA_PORT, parse_size, start_twin_camera
from app.sim.emulators.entry import run_main
from app.sim.emulators.ur_backend import build_backend
from app.sim.emulators.ur_controller import URController
from app.sim.emulators.ur_dashboard import serve_dashboard
from app.sim.emulators.ur_rtde_server import RTDEHub
from app.sim.emulators.ur_script_port import serve_script_port

log = logging.getLogger(__name__)

PORTS = {"rtde": 30004, "dashboard": 29999, "script": 30003}
PARENT_POLL_S = 0.2
RESYNC_AFTER_S = 0.05  # a cycle this late (a stall) restarts the schedule instead of bursting to catch up


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.2", help="loopback address to bind (127.0.0.x)")
    parser.add_argument("--profile", default="sim", help="profile for the home joints and TCP offset")
    parser.add_argument(
        "--backend",
        choices=("twin", "kinematic"),
        default="twin",
        help="twin: the MuJoCo twin arm follows the controller (default); kinematic: joint "
        "targets tracked exactly, cheaper and deterministic (tests use it)",
    )
    parser.add_argument(
        "--unlock-delay-s",
        type=float,
        default=5.0,
        help="how long after a protective stop 'unlock protective stop' is refused (UR: 5 s)",
    )
    parser.add_argument(
        "--ignore-stdin", action="store_true", help="do not exit when stdin closes (the parent watch stays)"
    )
    parser.add_argument(
        "--camera-port",
        type=int,
        default=DEFAULT_CAMERA_PORT,
        help=f"twin backend: serve the wrist camera as MJPEG over HTTP on this port of --host "
        f"(default {DEFAULT_CAMERA_PORT}; 0: no camera)",
    )
    parser.add_argument("--camera-fps", type=float, default=None, help="default: the profile's camera.fps")
    parser.add_argument(
        "--camera-size", type=parse_size, default=None, metavar="WxH", help="default: the profile's camera"
    )
    parser.add_argument(
        "--no-realtime",
        action="store_true",
        help="keep normal scheduling (by default the emulator asks for SCHED_FIFO, as the "
        "real controller is a real-time system; without permission it keeps normal priority)",
    )


def loopback_address(host: str) -> str:
    """The IPv4 address for ``host``; ConfigError unless it is a loopback address."""
    try:
        address = socket.gethostbyname(host)
    except OSError as exc:
        raise ConfigError(f"emulator host {host!r} does not resolve ({exc}): use 127.0.0.x") from exc
    if not ipaddress.ip_address(address).is_loopback:
        raise ConfigError(
            f"refusing to serve the UR emulator on {host} ({address}): it is not a loopback address, and a "
            f"fake controller must never answer on a network where a client could take it for a robot; "
            f"use 127.0.0.x (for example --host 127.0.0.2)"
        )
    return address


def _listen(address: str, port: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((address, port))
    except OSError as exc:
        sock.close()
        raise ConfigError(
            f"cannot listen on {address}:{port} ({exc.strerror}): another emulator or program holds it; "
            f"choose another loopback address with --host"
        ) from exc
    sock.listen(8)
    return sock


def request_realtime() -> str:
    """Real-time scheduling for this process (inherited by the threads started later), if allowed.

    A loaded test machine otherwise stalls the 500 Hz cycle for tens of milliseconds, which a client
    rightly reads as a dead controller.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        return "SCHED_FIFO"
    except (OSError, AttributeError):
        pass
    try:
        os.nice(-10)
        return "nice -10"
    except OSError:
        return "normal"


def _emit(event: dict) -> None:
    sys.stdout.write(json.dumps(event) + "\n")
    sys.stdout.flush()


def run_cycle(ctrl: URController, hub: RTDEHub, stop: threading.Event) -> None:
    """The controller's fixed-rate loop: tick, stream, sleep to the next period boundary."""
    period = ctrl.period_s
    next_t = time.perf_counter()
    try:
        while not stop.is_set():
            ctrl.tick()
            hub.stream(ctrl.tick_count)
            next_t += period
            delay = next_t - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
                continue
            ctrl.cycle_stats["late_cycles"] += 1
            ctrl.cycle_stats["max_late_ms"] = max(ctrl.cycle_stats["max_late_ms"], -delay * 1000)
            if delay < -RESYNC_AFTER_S:
                log.debug("controller cycle %.1f ms late: restarting the schedule", -delay * 1000)
                next_t = time.perf_counter()
    except Exception:
        log.exception("the controller cycle failed: stopping the emulator")
        stop.set()


def apply_command(ctrl: URController, line: str, camera=None) -> dict:
    """One fault-switch line from stdin -> the JSON answer."""
    words = line.split()
    try:
        name, rest = words[0], words[1:]
        if name == "protective_stop":
            ctrl.protective_stop("requested on the emulator's control channel")
        elif name == "emergency_stop" and rest in (["on"], ["off"]):
            ctrl.emergency_stop(rest == ["on"])
        elif name == "stop_program":
            ctrl.stop_program("requested on the emulator's control channel")
        elif name == "freeze" and len(rest) == 1:
            ctrl.stream_frozen_until = time.monotonic() + float(rest[0]) / 1000.0
        elif name == "remote_control" and rest in (["on"], ["off"]):
            ctrl.remote_control = rest == ["on"]
        elif name == "place" and len(rest) == 6:
            ctrl.place(np.array([float(v) for v in rest]))
        elif name == "camera" and rest in (["on"], ["off"]) and camera is not None:
            camera.set_paused(rest == ["off"])
        elif name == "state":
            extra = {} if camera is None else {"camera": camera.stats()}
            return {"event": "state", "command": line, **ctrl.state_report(), **extra}
        else:
            raise ConfigError(
                f"unknown emulator command {line!r}: see python -m app.sim.emulators.ur_main -h"
            )
    except (AppError, ValueError, IndexError) as exc:
        return {"event": "error", "command": line, "error": str(exc)}
    return {"event": "ack", "command": line}


def _watch_stdin(ctrl: URController, stop: threading.Event, camera=None) -> None:
    for raw in sys.stdin:
        line = raw.strip()
        if line == "quit":
            break
        if line:
            _emit(apply_command(ctrl, line, camera))
    stop.set()


def _watch_parent(stop: threading.Event) -> None:
    parent = os.getppid()
    while not stop.wait(PARENT_POLL_S):
        if os.getppid() != parent:
            log.info("parent process %d is gone: exiting", parent)
            stop.set()


def _start_threads(ctrl: URController, hub: RTDEHub, listeners: dict, stop: threading.Event) -> None:
    targets: list[tuple[Callable[..., None], tuple[object, ...]]] = [
        (hub.serve, (listeners["rtde"], stop)),
        (serve_dashboard, (listeners["dashboard"], ctrl, stop)),
        (serve_script_port, (listeners["script"], ctrl, stop)),
        (run_cycle, (ctrl, hub, stop)),
        (_watch_parent, (stop,)),
    ]
    for target, args in targets:
        threading.Thread(target=target, args=args, daemon=True, name=f"ur-{target.__name__}").start()


def run(args: argparse.Namespace) -> int:
    """Entry point for ``python -m app emulate ur`` (argparse namespace from ``add_arguments``)."""
    address = loopback_address(args.host)
    scheduling = "normal" if args.no_realtime else request_realtime()
    profile = load_profile(args.profile)
    listeners = {name: _listen(address, port) for name, port in PORTS.items()}
    camera_size = _camera_size_px(args, profile)
    backend = build_backend(args.backend, profile, camera_size)
    ctrl = URController(
        backend,
        np.concatenate([profile.arm.tcp_offset_m, [0.0, 0.0, 0.0]]),
        period_s=0.002,
        unlock_delay_s=args.unlock_delay_s,
    )
    hub = RTDEHub(ctrl)
    stop = threading.Event()
    camera = None
    try:
        camera = _start_camera(args, address, profile, backend)
        _start_threads(ctrl, hub, listeners, stop)
        _emit(
            {
                "event": "listening",
                "host": address,
                "ports": PORTS,
                "backend": backend.name,
                "camera": None if camera is None else camera.url,
                "pid": os.getpid(),
                "scheduling": scheduling,
            }
        )
        log.info("UR emulator on %s (backend %s, %s scheduling)", address, backend.name, scheduling)
        if not args.ignore_stdin:  # after "listening": every answer on stdout follows it
            threading.Thread(
                target=_watch_stdin, args=(ctrl, stop, camera), daemon=True, name="ur-stdin"
            ).start()
        stop.wait()
    finally:
        stop.set()
        if camera is not None:
            camera.close()
        for sock in listeners.values():
            sock.close()
        backend.close()
    return 0


def _camera_size_px(args: argparse.Namespace, profile: Profile) -> tuple[int, int] | None:
    """The wrist camera stream's (width, height), or None without one (kinematic, --camera-port 0)."""
    if args.backend != "twin" or not args.camera_port:
        return None
    return args.camera_size or (profile.camera.width_px, profile.camera.height_px)


def _start_camera(args: argparse.Namespace, address: str, profile: Profile, backend):
    """Start the twin's wrist camera stream, or return None when there is none."""
    size = _camera_size_px(args, profile)
    twin_cell = getattr(backend, "twin_cell", None)
    if size is None or twin_cell is None:
        return None
    fps = args.camera_fps or profile.camera.fps
    server, _ = start_twin_camera(twin_cell, address, args.camera_port, fps, size, profile.camera.noise_std)
    return server


def main(argv: list[str] | None = None) -> int:
    return run_main("ur-emulator", __doc__.split("\n\n")[0], add_arguments, run, argv)


if __name__ == "__main__":
    sys.exit(main())
