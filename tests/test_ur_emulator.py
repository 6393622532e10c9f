"""The UR emulator on the wire: RTDE framing and recipes, dashboard replies, process lifetime.

These talk raw sockets (no ur_rtde) so that a framing mistake shows as itself; test_ur_rtde_client.py runs
the real client against the same emulator.
"""

from __future__ import annotations

import argparse
import socket
import struct
import subprocess
import sys
import time

import numpy as np
import pytest
from ur_fixtures import (
    REPO_ENV,
    dashboard_command,
    emulator_lifetime,
    free_loopback_host,
    start_emulator,
    wait_gone,
)

from app.config.schema import ArmConfig
from app.errors import ConfigError
from app.sim.emulators.ur_main import loopback_address

pytestmark = pytest.mark.timeout(60)


@pytest.fixture(scope="module")
def ur_emulator():
    yield from emulator_lifetime()


def _send(sock: socket.socket, msg_type: str, payload: bytes = b"") -> None:
    sock.sendall(struct.pack(">HB", 3 + len(payload), ord(msg_type)) + payload)


def _recv_exact(sock: socket.socket, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        assert chunk, "the emulator closed the connection"
        data += chunk
    return data


def _recv(sock: socket.socket) -> tuple[str, bytes]:
    size, msg_type = struct.unpack(">HB", _recv_exact(sock, 3))
    return chr(msg_type), _recv_exact(sock, size - 3)


def _request(sock: socket.socket, msg_type: str, payload: bytes = b"") -> bytes:
    _send(sock, msg_type, payload)
    while True:
        got_type, body = _recv(sock)
        if got_type == msg_type:
            return body


def _rtde(host: str) -> socket.socket:
    sock = socket.create_connection((host, 30004), timeout=5)
    assert _request(sock, "V", struct.pack(">H", 2)) == b"\x01"
    return sock


def test_handshake_version_and_output_recipe(ur_emulator):
    with _rtde(ur_emulator.host) as sock:
        major, minor, bugfix, _build = struct.unpack(">IIII", _request(sock, "v"))
        assert (major, minor, bugfix) == (5, 15, 0)
        reply = _request(
            sock, "O", struct.pack(">d", 500.0) + b"timestamp,actual_q,robot_mode,no_such_field,"
        )
        assert reply[1:].decode() == "DOUBLE,VECTOR6D,INT32,NOT_FOUND"
        names = b"timestamp,actual_q,runtime_state,safety_status_bits,output_int_register_0,"
        reply = _request(sock, "O", struct.pack(">d", 500.0) + names)
        recipe_id, types = reply[0], reply[1:].decode()
        assert types == "DOUBLE,VECTOR6D,UINT32,UINT32,INT32"
        assert _request(sock, "S") == b"\x01"
        layout = struct.Struct(">B d 6d I I i")
        stamps = []
        for _ in range(20):
            msg_type, body = _recv(sock)
            if msg_type != "U":
                continue
            rid, stamp, *q, runtime, safety_bits, _out0 = layout.unpack(body)
            assert rid == recipe_id and runtime == 1 and safety_bits == 1  # no program yet, safety normal
            np.testing.assert_allclose(q, ArmConfig().home_joints_rad, atol=1e-12)
            stamps.append(stamp)
    steps = np.diff(stamps)
    assert np.all(steps > 0) and np.median(steps) == pytest.approx(0.002)  # one package per 2 ms cycle


def test_input_recipes_are_numbered_per_connection_and_decoded_with_their_layout(ur_emulator):
    with _rtde(ur_emulator.host) as sock:
        first = _request(sock, "I", b"input_int_register_40,input_double_register_40,")
        second = _request(sock, "I", b"input_double_register_41,input_int_register_41,")
        assert (first[0], first[1:].decode()) == (1, "INT32,DOUBLE")
        assert (second[0], second[1:].decode()) == (2, "DOUBLE,INT32")
        _send(sock, "U", bytes([2]) + struct.pack(">di", 2.5, 7))
        _send(sock, "U", bytes([1]) + struct.pack(">i", 9))  # short package: padded, not rejected
        names = (
            b"input_double_register_41,input_int_register_41,input_int_register_40,input_double_register_40,"
        )
        recipe_id = _request(sock, "O", struct.pack(">d", 500.0) + names)[0]
        assert _request(sock, "S") == b"\x01"
        layout = struct.Struct(">B d i i d")
        deadline = time.monotonic() + 2
        while time.monotonic() < deadline:
            msg_type, body = _recv(sock)
            if msg_type == "U" and body[0] == recipe_id and layout.unpack(body)[1:] == (2.5, 7, 9, 0.0):
                return
        pytest.fail("the input registers did not read back as written")


def test_an_input_owned_by_another_connection_is_in_use(ur_emulator):
    owner = _rtde(ur_emulator.host)
    assert _request(owner, "I", b"input_int_register_45,")[0] == 1
    with _rtde(ur_emulator.host) as other:
        reply = _request(other, "I", b"input_double_register_45,input_int_register_45,")
        assert (reply[0], reply[1:].decode()) == (0, "DOUBLE,IN_USE")
        owner.close()  # released when its connection ends
        deadline = time.monotonic() + 2
        while _request(other, "I", b"input_int_register_45,")[0] == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert _request(other, "I", b"input_int_register_46,")[0] != 0


def test_dashboard_answers_what_ur_rtde_checks(ur_emulator):
    host = ur_emulator.host
    assert dashboard_command(host, "PolyscopeVersion").startswith("URSoftware 5.15.0.")
    assert dashboard_command(host, "get serial number").isdigit()
    assert dashboard_command(host, "is in remote control") == "true"
    assert dashboard_command(host, "stop") == "Stopped"  # also when nothing runs
    assert dashboard_command(host, "robotmode") == "Robotmode: RUNNING"
    assert dashboard_command(host, "safetystatus") == "Safetystatus: NORMAL"
    assert dashboard_command(host, "unlock protective stop") == "Protective stop releasing"
    assert dashboard_command(host, "make coffee").startswith("could not understand")


def test_fault_switch_errors_are_reported(ur_emulator):
    from app.errors import HardwareError

    with pytest.raises(HardwareError, match="unknown emulator command"):
        ur_emulator.command("explode")


def test_non_loopback_hosts_are_refused():
    with pytest.raises(ConfigError, match="not a loopback address"):
        loopback_address("192.0.2.7")
    assert loopback_address("localhost") == "127.0.0.1"
    from app.cli import emulate_cmd

    parser = argparse.ArgumentParser()
    emulate_cmd.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["emulate", "ur", "--host", "10.20.30.40"])
    with pytest.raises(ConfigError, match=r"refusing to serve the UR emulator on 10\.20\.30\.40"):
        args.func(args)


def test_emulator_exits_when_stdin_closes():
    emulator = start_emulator()
    pid = emulator.pid
    emulator.close()  # closes stdin only; the process must end by itself
    assert wait_gone(pid)


def test_emulator_exits_when_its_parent_dies():
    """With stdin ignored, the parent watch alone must end an orphaned emulator."""
    host = free_loopback_host()
    launcher = (
        "import subprocess, sys;"
        f"p = subprocess.Popen([sys.executable, '-m', 'app.sim.emulators.ur_main', '--host', '{host}',"
        " '--backend', 'kinematic', '--ignore-stdin'], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL);"
        "p.stdout.readline(); print(p.pid, flush=True)"
    )
    out = subprocess.run(
        [sys.executable, "-c", launcher], capture_output=True, text=True, timeout=30, env=REPO_ENV
    )
    pid = int(out.stdout.strip())
    assert wait_gone(pid, timeout_s=5.0), f"orphaned emulator {pid} kept running"
