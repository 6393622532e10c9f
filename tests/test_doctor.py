"""``python -m app doctor``: each unreachable device named, with a non-zero exit; ``--move`` passes on the
twin and on the real drivers against the emulators (UR with the twin backend and its camera stream, RG6)."""

from __future__ import annotations

import json

import pytest
from helpers_contract import (
    LOAD_STOPS,
    SIM_PROFILE,
    closed_port,
    emulated_profile_path,
    free_contract_host,
    rg6_emulator_lifetime,
    ur_emulator_lifetime,
)

import app.cli.collect_cmd  # noqa: F401  (imported now: its ProgressBar binds sys.stderr at import time)
from app.cli import main

pytestmark = pytest.mark.timeout(180)

DEVICES = ("arm", "gripper", "camera")


def run_doctor_cli(capsys, *args: str) -> tuple[int, dict]:
    code = main(["doctor", *args, "--json"])
    out = capsys.readouterr().out.strip().splitlines()
    return code, json.loads(out[-1])


@pytest.fixture(scope="module")
def ur_emulator():
    yield from ur_emulator_lifetime(camera=True)


@pytest.fixture(scope="module")
def rg6_emulator():
    yield from rg6_emulator_lifetime()


def test_every_unreachable_device_is_named_and_the_exit_code_is_non_zero(tmp_path, capsys):
    host = free_contract_host()  # loopback, nothing listens on its UR or camera ports
    port = closed_port()
    profile = tmp_path / "nowhere.toml"
    profile.write_text(f"""
name = "nowhere"
kind = "real"
[arm]
host = "{host}"
connect_timeout_s = 1.0
[gripper]
host = "127.0.0.1"
port = {port}
[camera]
source = "url"
device = "http://{host}:8081/wrist.mjpg"
""")
    code, report = run_doctor_cli(capsys, "--profile", str(profile))
    assert code == 1 and report["ok"] is False
    expected = {"arm": f"UR5e at {host}", "gripper": f"RG6 at 127.0.0.1:{port}", "camera": f"{host}:8081"}
    for name, address in expected.items():
        device = report["devices"][name]
        assert device["reachable"] is False and device["ok"] is False
        assert address in device["message"] and f"the {name}" in device["message"], device["message"]
    assert "unreachable" in report["devices"]["arm"]["message"]

    assert main(["doctor", "--profile", str(profile)]) == 1
    human = capsys.readouterr().out
    for name in DEVICES:
        assert any(line.split()[:2] == [name, "FAIL"] for line in human.splitlines()), human
    assert "FAILED" in human.splitlines()[-1]


def test_doctor_move_passes_on_the_twin(capsys):
    code, report = run_doctor_cli(capsys, "--profile", str(SIM_PROFILE), "--move")
    assert code == 0 and report["ok"] is True, report
    arm, gripper, camera = (report["devices"][n] for n in DEVICES)
    assert arm["info"]["robot_mode"] == "RUNNING" and len(arm["info"]["tcp_pose_in_base"]) == 6
    assert arm["move"]["ok"] and arm["move"]["rise_mm"] == pytest.approx(5.0, abs=1.0)
    assert arm["move"]["return_error_mm"] < 1.0
    assert gripper["move"]["ok"] and gripper["move"]["widths_mm"] == pytest.approx(
        [100.0, 70.0, 100.0], abs=2
    )
    assert camera["info"]["rate_fps"] == pytest.approx(30.0, rel=0.1)


def test_doctor_move_passes_against_the_emulators(ur_emulator, rg6_emulator, tmp_path, capsys):
    profile = emulated_profile_path(tmp_path, ur_emulator.host, rg6_emulator.port)
    for _ in range(3):  # a loaded 2-core machine can stop a move even after the doctor's own retries
        code, report = run_doctor_cli(capsys, "--profile", str(profile), "--move")
        load_stop = any(stop in report["devices"]["arm"]["message"] for stop in LOAD_STOPS)
        if code == 0 or not load_stop:
            break
    others_ok = all(report["devices"][n]["ok"] for n in ("gripper", "camera"))
    if code != 0 and others_ok and load_stop:
        pytest.skip(f"machine too loaded for 500 Hz streaming: {report['devices']['arm']['message']}")
    assert code == 0 and report["ok"] is True, report
    assert report["kind"] == "real"
    arm, gripper, camera = (report["devices"][n] for n in DEVICES)
    assert arm["info"]["polyscope"].startswith("URSoftware 5") and arm["info"]["safety_status"] == "NORMAL"
    assert arm["move"]["rise_mm"] == pytest.approx(5.0, abs=1.0)
    assert gripper["info"]["product"] == "RG6" and gripper["info"]["status_bits"] == "0x00"
    assert gripper["move"]["widths_mm"] == pytest.approx([100.0, 70.0, 100.0], abs=2)
    assert camera["info"]["mode"].startswith("640x480") and camera["info"]["rate_fps"] > 15.0
    assert camera["info"]["frame_age_ms"] < 200.0
