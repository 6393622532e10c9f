"""The RG6 emulator on the wire: register map, busy race, ignored grips, faults, process lifetime."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from pymodbus.client import ModbusTcpClient
from rg6_fixtures import REPO_ROOT, rg6_emulator_factory  # noqa: F401 (fixture)

from app.errors import ConfigError
from app.hw.rg6_registers import parse_status_block
from app.sim.emulators.rg6_model import RG6FingerModel
from app.sim.emulators.rg6_server import check_loopback

UNIT = 65


@pytest.fixture
def wire(rg6_emulator_factory):  # noqa: F811
    emulator = rg6_emulator_factory()  # real time, to see the busy race at its real size
    client = ModbusTcpClient("127.0.0.1", port=emulator.port, timeout=1.0, retries=0)
    assert client.connect()
    yield emulator, client
    client.close()


def status(client: ModbusTcpClient):
    return parse_status_block(client.read_holding_registers(258, count=18, device_id=UNIT).registers)


def test_register_map(wire):
    _, client = wire
    common = client.read_holding_registers(1536, count=25, device_id=UNIT).registers
    assert common[0] == 0x21
    assert (common[4] >> 8, common[4] & 0xFF, common[5]) == (1, 10, 7)
    serial = b"".join(bytes((r >> 8, r & 0xFF)) for r in common[9:25])
    assert serial.startswith(b"RG6-EMULATOR")
    block = client.read_holding_registers(258, count=18, device_id=UNIT).registers
    gaps = [block[a - 258] for a in (*range(259, 263), 265, 266, *range(269, 275))]
    assert gaps == [0] * len(gaps)
    assert block[267 - 258] == 1600 and block[275 - 258] == 1600
    assert client.write_register(267, 5, device_id=UNIT).isError()  # read-only
    assert client.read_holding_registers(100, count=1, device_id=UNIT).isError()  # undefined
    assert client.write_register(1, 1700, device_id=UNIT).isError()  # above the RG6 range


def test_busy_rises_late_then_motion_ends_at_target(rg6_emulator_factory):  # noqa: F811
    # A longer delay than the default 20 ms, so a loaded machine still reads before busy rises.
    emulator = rg6_emulator_factory("--busy-delay-s", "0.3")
    client = ModbusTcpClient("127.0.0.1", port=emulator.port, timeout=1.0, retries=0)
    assert client.connect()
    client.write_registers(0, [200, 1000, 16], device_id=UNIT)
    first = status(client)
    assert not first.busy and first.width_mm == pytest.approx(160.0)  # the race drivers must handle
    time.sleep(0.45)
    moving = status(client)
    assert moving.busy and moving.width_mm < 160.0
    deadline = time.monotonic() + 3.0
    while status(client).busy and time.monotonic() < deadline:
        time.sleep(0.01)
    done = status(client)
    assert not done.busy and not done.grip_detected
    assert done.width_mm == pytest.approx(100.0, abs=0.2)
    client.close()


def test_grip_while_busy_is_ignored_and_stop_is_accepted(wire):
    _, client = wire
    client.write_registers(0, [200, 0, 16], device_id=UNIT)
    time.sleep(0.1)
    assert status(client).busy
    client.write_registers(0, [200, 1500, 16], device_id=UNIT)  # ignored: still closing
    time.sleep(0.1)
    closing = status(client)
    assert closing.busy and closing.width_mm < 150.0
    client.write_register(2, 8, device_id=UNIT)
    stopped = status(client)
    assert not stopped.busy
    time.sleep(0.1)
    assert status(client).width_mm == pytest.approx(stopped.width_mm, abs=0.1)


def test_closing_on_an_object_stops_at_it_with_grip(wire):
    emulator, client = wire
    emulator.command("object 55")
    client.write_registers(0, [400, 0, 16], device_id=UNIT)
    deadline = time.monotonic() + 3.0
    time.sleep(0.05)
    while status(client).busy and time.monotonic() < deadline:
        time.sleep(0.01)
    held = status(client)
    assert held.grip_detected and held.width_mm == pytest.approx(55.0, abs=0.2)


def test_safety_fault_sets_bit_6_and_refuses_motion(wire):
    emulator, client = wire
    emulator.command("fault safety")
    client.write_registers(0, [200, 500, 16], device_id=UNIT)
    time.sleep(0.1)
    s = status(client)
    assert s.status_bits & 0x40 and not s.busy and s.width_mm == pytest.approx(160.0)


def test_full_stroke_takes_about_1_4_s_of_emulator_time():
    now = [0.0]
    model = RG6FingerModel(wall_clock=lambda: now[0])
    assert model.grip(0.0, with_offset=True)
    now[0] = 0.02 + 1.39
    assert model.readout().busy and model.readout().width_mm > 0.0
    now[0] = 0.02 + 1.41
    assert model.readout().width_mm == pytest.approx(0.0, abs=1e-6)
    assert not model.grip(100.0, with_offset=True)  # settling: still busy, ignored
    now[0] = 2.0
    assert not model.readout().busy


@pytest.mark.parametrize("host", ["192.168.1.1", "0.0.0.0", "example.com"])
def test_refuses_a_non_loopback_host(host):
    with pytest.raises(ConfigError, match="binds only to a loopback address"):
        check_loopback(host)
    result = subprocess.run(
        [sys.executable, "-m", "app.sim.emulators.rg6_main", "--host", host, "--port", "0"],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=30,
        stdin=subprocess.DEVNULL,
    )
    assert result.returncode == 2 and "loopback" in result.stderr


def test_emulator_exits_when_its_parent_dies():
    # A parent that starts the emulator, prints its pid and is then killed without cleaning up.
    parent_code = textwrap.dedent(
        """
        import subprocess, sys, time
        child = subprocess.Popen([sys.executable, "-m", "app.sim.emulators.rg6_main", "--port", "0"],
                                 stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        child.stdout.readline()
        print(child.pid, flush=True)
        time.sleep(60)
        """
    )
    parent = subprocess.Popen(
        [sys.executable, "-c", parent_code], cwd=REPO_ROOT, stdout=subprocess.PIPE, text=True
    )
    child_pid = int(parent.stdout.readline())
    parent.kill()
    parent.wait(timeout=5)
    parent.stdout.close()
    deadline = time.monotonic() + 10.0
    while _alive(child_pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    survived = _alive(child_pid)
    if survived:
        os.kill(child_pid, signal.SIGKILL)  # never leave it behind, even when the test fails
    assert not survived, "the emulator outlived its parent"


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_cli_entry_serves_and_exits_when_stdin_closes():
    proc = subprocess.Popen(
        [sys.executable, "-m", "app", "emulate", "rg6", "--port", "0", "--object-width-mm", "40"],
        cwd=REPO_ROOT,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        ready = json.loads(proc.stdout.readline())
        assert ready["event"] == "listening" and ready["unit_id"] == UNIT
        client = ModbusTcpClient("127.0.0.1", port=ready["port"], timeout=1.0, retries=0)
        assert client.connect()
        assert client.read_holding_registers(1536, count=1, device_id=UNIT).registers == [0x21]
        client.close()
        proc.stdin.close()
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
        proc.stdout.close()
