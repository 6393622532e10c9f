"""UR emulator fixtures: one emulator process per test module, each on its own loopback address
(127.0.<100 + xdist worker>.<n>), so modules and workers run in parallel. The emulator exits when its
stdin closes or this process dies; teardown closes it and checks that the process is gone.

``DriverChild`` runs a ``UR5eArm`` in a spawned process for the fault scenarios: a driver bug that hung
inside ur_rtde (which holds the GIL in places) would otherwise hang the whole test run, so the parent
waits with a timeout and kills the child.
"""

from __future__ import annotations

import dataclasses
import itertools
import multiprocessing
import os
import re
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from app.config.schema import ArmConfig, MotionConfig
from app.sim.emulators.ur_launch import UREmulatorProcess

UR_PORTS = (30004, 29999, 30003)
REPO_ROOT = Path(__file__).resolve().parents[1]
REPO_ENV = dict(os.environ, PYTHONPATH=str(REPO_ROOT))  # for `python -m app...` in a child process
_host_numbers = itertools.count(2)


def worker_index(spread: int) -> int:
    """This xdist worker's number (0 without xdist) modulo ``spread``: picks its own 127.0.x range."""
    digits = re.sub(r"\D", "", os.environ.get("PYTEST_XDIST_WORKER", "gw0"))
    return int(digits or 0) % spread


def port_free(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError:
            return False
    return True


def ports_free(host: str) -> bool:
    return all(port_free(host, port) for port in UR_PORTS)


def free_loopback_host() -> str:
    for _ in range(250):
        host = f"127.0.{100 + worker_index(100)}.{next(_host_numbers)}"
        if ports_free(host):
            return host
    raise RuntimeError("no loopback address with free UR ports in 127.0.1xx.2-251")


def start_emulator(**kwargs) -> UREmulatorProcess:
    kwargs.setdefault("unlock_delay_s", 0.0)  # tests unlock at once; the 5 s rule has its own test
    # exact (the tests assert 1e-9 agreement) and cheap; the twin backend has its own test
    kwargs.setdefault("backend", "kinematic")
    return UREmulatorProcess(free_loopback_host(), **kwargs).start()


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie still answers kill(0): look at its state
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def wait_gone(pid: int, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if not pid_alive(pid):
            return True
        time.sleep(0.02)
    return False


def emulator_lifetime(**kwargs):
    """Body of a module-scoped fixture: ``yield from emulator_lifetime()``. Checks the process is gone."""
    emulator = start_emulator(**kwargs)
    pid = emulator.pid
    yield emulator
    emulator.close()
    assert wait_gone(pid), f"UR emulator process {pid} outlived its test module"


def dashboard_command(host: str, command: str, timeout_s: float = 2.5) -> str:
    """One dashboard command over the real protocol; returns the reply line."""
    with socket.create_connection((host, 29999), timeout=timeout_s) as sock:
        reader = sock.makefile("r")
        reader.readline()  # welcome
        sock.sendall((command + "\n").encode())
        return reader.readline().strip()


def arm_config(host: str, **overrides) -> ArmConfig:
    return dataclasses.replace(ArmConfig(), host=host, **overrides)


# ----- the driver in a child process ------------------------------------------------------------------------
def _state_summary(arm) -> dict:
    s = arm.read_state()
    return {
        "tcp_pose": s.tcp_pose_in_base.tolist(),
        "joints": s.joints_rad.tolist(),
        "robot_mode": s.robot_mode,
        "safety_status": s.safety_status,
        "program_running": s.program_running,
        "connected": s.connected,
        "fault": arm.fault,
    }


def _servo_until_fault(arm, conn, max_s: float, stale_after_cycles: int) -> tuple:
    """Stream a slow sway around the current pose until the driver raises; report when and how."""
    from app.errors import HardwareError

    arm.stale_after_cycles = stale_after_cycles
    pose0 = arm.read_state().tcp_pose_in_base.copy()
    cycle_starts: list[float] = []
    t0 = time.monotonic()
    try:
        while time.monotonic() - t0 < max_s:
            k = len(cycle_starts)
            cycle_starts.append(time.monotonic())
            pose = pose0.copy()
            pose[0] += 0.01 * np.sin(2 * np.pi * 0.5 * k * arm.period_s)
            arm.servo_tcp(pose)
            arm.wait_period()
            if k == 50:
                conn.send(("streaming", time.monotonic()))
    except HardwareError as exc:
        raised_at = time.monotonic()
        t_stop = time.monotonic()
        arm.stop()  # what the control layer's finally does: must return promptly
        return ("raised", raised_at, str(exc), cycle_starts[-400:], time.monotonic() - t_stop)
    finally:
        if len(cycle_starts) <= 50:
            conn.send(("streaming", time.monotonic()))  # unblock the parent if it failed early
    return ("no_fault", len(cycle_starts))


def _driver_child_main(conn, host: str) -> None:
    from app.hw.ur5e import UR5eArm

    arm = UR5eArm(arm_config(host), MotionConfig())
    while True:
        try:
            op, *args = conn.recv()
        except EOFError:  # the test process is gone
            return
        try:
            if op == "connect":
                arm.connect()
                reply = ("ok", _state_summary(arm))
            elif op == "reconnect":
                arm.reconnect()
                reply = ("ok", _state_summary(arm))
            elif op == "servo_until_fault":
                reply = _servo_until_fault(arm, conn, *args)
            elif op == "state":
                reply = ("ok", _state_summary(arm))
            elif op == "close":
                arm.close()
                conn.send(("ok",))
                return
            else:
                reply = ("error", f"unknown op {op}")
        except Exception as exc:  # report every failure to the parent instead of dying silently
            reply = ("error", f"{type(exc).__name__}: {exc}")
        conn.send(reply)


class DriverChild:
    """A UR5eArm in its own process; every call has a deadline, after which the child is killed."""

    def __init__(self, host: str):
        self.host = host
        ctx = multiprocessing.get_context("spawn")
        self.conn, child_conn = ctx.Pipe()
        self.proc = ctx.Process(target=_driver_child_main, args=(child_conn, host), daemon=True)
        self.proc.start()

    def _receive(self, timeout_s: float, what: str) -> tuple:
        if not self.conn.poll(timeout_s):
            self.kill()
            pytest.fail(f"the driver hung: no answer to {what} within {timeout_s} s (child killed)")
        return self.conn.recv()

    def call(self, op: str, *args, timeout_s: float = 20.0) -> tuple:
        self.conn.send((op, *args))
        return self._receive(timeout_s, op)

    def start_servo(self, stale_after_cycles: int, max_s: float = 8.0, timeout_s: float = 20.0) -> float:
        """Start streaming; returns once the loop runs (the child's monotonic time of cycle 50)."""
        self.conn.send(("servo_until_fault", max_s, stale_after_cycles))
        reply = self._receive(timeout_s, "servo start")
        assert reply[0] == "streaming", reply
        return reply[1]

    def servo_result(self, timeout_s: float = 15.0) -> tuple:
        return self._receive(timeout_s, "the servo loop's end")

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(5)

    def close(self) -> None:
        if self.proc.is_alive():
            try:
                self.call("close", timeout_s=20.0)
            finally:
                self.kill()
