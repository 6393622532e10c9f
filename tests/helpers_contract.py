"""Rigs for the shared contract suite (tests/test_contract_*.py), the doctor and the emulated-cell tests.

A rig holds one device behind its contract plus what a test needs around it: the cell clock, and for
the real drivers the emulator processes they talk to. The same test functions run over ``twin`` (the
MuJoCo twin, fast clock) and ``real`` (UR5eArm / RG6Gripper / OpenCvCamera against the protocol emulators
on loopback). Emulators run in their own processes on 127.0.<200 + xdist worker>.<n> (the UR and RG6
fixtures use 127.0.1xx and port 0, so parallel modules never collide) and are checked gone afterwards.
"""

from __future__ import annotations

import dataclasses
import itertools
import socket
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from rg6_fixtures import EmulatorProcess
from ur_fixtures import port_free, ports_free, wait_gone, worker_index

from app.sim.emulators.camera_twin import DEFAULT_CAMERA_PORT
from app.sim.emulators.ur_launch import UREmulatorProcess

REPO_ROOT = Path(__file__).resolve().parents[1]
SIM_PROFILE = REPO_ROOT / "profiles" / "sim.toml"
EMULATED_PROFILE = REPO_ROOT / "profiles" / "emulated.toml"
CUBE_WIDTH_MM = 50.0  # the twin cube, 50 mm across
# The real arm's stale-state watch (40 cycles, 80 ms) trips on this shared VM's scheduling stalls; the
# contract suite tests the contract, the fault watch has its own tests (test_ur_faults.py).
CONTRACT_STALE_AFTER_CYCLES = 250
# How a stalled PC or emulator stops motion on this VM: the motion loop's deadline (app.control.motion) or
# the driver's stale-state watch. Tests that move the real drivers retry these, as an operator would.
LOAD_STOPS = ("control loop watchdog", "no new robot state")
_host_numbers = itertools.count(2)


def free_contract_host() -> str:
    """A loopback address whose UR and camera ports are free, in this worker's 127.0.2xx range."""
    for _ in range(250):
        host = f"127.0.{200 + worker_index(50)}.{next(_host_numbers)}"
        if ports_free(host) and port_free(host, DEFAULT_CAMERA_PORT):
            return host
    raise RuntimeError("no loopback address with free UR and camera ports in 127.0.2xx.2-251")


def closed_port(host: str = "127.0.0.1") -> int:
    """A TCP port on ``host`` where nothing listens (bound, then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


def ur_emulator_lifetime(camera: bool, profile: str = "sim", camera_size_px: tuple[int, int] | None = None):
    """Body of a fixture: a UR emulator with the twin backend (and its wrist camera); checked gone after."""
    extra = ("--camera-port", "0") if not camera else ()
    if camera and camera_size_px:
        extra = ("--camera-size", f"{camera_size_px[0]}x{camera_size_px[1]}")
    emulator = UREmulatorProcess(
        free_contract_host(), backend="twin", profile=profile, unlock_delay_s=0.0, extra_args=extra
    ).start()
    pid = emulator.pid
    try:
        yield emulator
    finally:
        emulator.close()
        assert wait_gone(pid), f"UR emulator process {pid} outlived its test module"


def rg6_emulator_lifetime(*extra_args: str):
    emulator = EmulatorProcess("--time-scale", "4", *extra_args)
    try:
        yield emulator
    finally:
        emulator.stop()
        assert emulator.proc.poll() is not None, "an RG6 emulator process outlived its test module"


def emulated_profile_path(tmp_dir: Path, ur_host: str, rg6_port: int) -> Path:
    """profiles/emulated.toml pointed at these emulators, written to ``tmp_dir``."""
    text = EMULATED_PROFILE.read_text()
    text = text.replace('host = "127.0.0.2"', f'host = "{ur_host}"').replace(
        "port = 5020", f"port = {rg6_port}"
    )
    text = text.replace("http://127.0.0.2:8081/", f"http://{ur_host}:{DEFAULT_CAMERA_PORT}/")
    assert ur_host in text and f"port = {rg6_port}" in text, "profiles/emulated.toml changed its layout"
    path = tmp_dir / "emulated_here.toml"
    path.write_text(text)
    return path


@dataclasses.dataclass
class Rig:
    """One device behind its contract, how to wait on its cell clock, and the real side's emulator."""

    kind: str  # "twin" or "real"
    device: Any
    clock: Any
    twin: Any = None  # the TwinCell (twin rigs)
    emulator: Any = None  # UREmulatorProcess or rg6 EmulatorProcess (real rigs)

    def wait(self, seconds: float) -> None:
        """Let ``seconds`` of cell time pass (the twin's fast clock steps physics meanwhile)."""
        self.clock.sleep(seconds)

    @contextmanager
    def object_between_fingers(self, width_mm: float = CUBE_WIDTH_MM):
        """Twin: the fingertips straddle the cube; emulator: an object of ``width_mm`` between the fingers."""
        if self.kind == "real":
            self.emulator.command(f"object {width_mm:g}")
            try:
                yield
            finally:
                self.emulator.command("object none")
            return
        home = np.array(self.twin.arm.read_state().joints_rad)
        self.twin.set_joints(joints_straddling_object(self.twin))
        try:
            yield
        finally:
            self.device.move(100.0, 40.0)
            self.twin.set_joints(home)


def joints_straddling_object(twin) -> np.ndarray:
    """Arm joints that put the TCP (fingertip centre) 5 mm above the twin object's centre, tool down."""
    from app.geometry import invert, pose_to_matrix
    from app.kinematics import inverse

    state = twin.arm.read_state()
    pose = np.array(state.tcp_pose_in_base, dtype=float)
    pose[:3] = np.asarray(twin.object_pose_in_base()[:3], dtype=float)
    pose[2] += 0.005
    t_flange_tcp = np.eye(4)
    t_flange_tcp[:3, 3] = twin.profile.arm.tcp_offset_m
    return inverse(pose_to_matrix(pose) @ invert(t_flange_tcp), np.asarray(state.joints_rad))
