"""An emulated real cell end to end: ``profiles/emulated.toml`` (kind real) pointed at the emulators, the
real drivers (ur_rtde, pymodbus, OpenCV over HTTP), ``teach`` from the arm's current pose, a 20-sample
``collect`` and a clean ``dataset check``, as an operator would run them on a real cell."""

from __future__ import annotations

import dataclasses
import json
import urllib.error
import urllib.request

import cv2
import numpy as np
import pytest
from helpers_contract import (
    CUBE_WIDTH_MM,
    LOAD_STOPS,
    closed_port,
    emulated_profile_path,
    rg6_emulator_lifetime,
    ur_emulator_lifetime,
)

import app.cli.collect_cmd  # noqa: F401  (imported now: its ProgressBar binds sys.stderr at import time)
from app.cell_factory import MonotonicClock, open_cell
from app.cli import main
from app.cli.emulate_cmd import profile_object_width_mm
from app.config import load_profile
from app.dataset import open_dataset
from app.errors import HardwareError

pytestmark = pytest.mark.timeout(240)

SAMPLES = 20
RESUMES = 8  # a loaded 2-core machine can stop the collection (LOAD_STOPS); an operator resumes it


@pytest.fixture(scope="module")
def ur_emulator():
    yield from ur_emulator_lifetime(camera=True, profile="emulated")  # its twin built from the same file


@pytest.fixture(scope="module")
def rg6_emulator():
    yield from rg6_emulator_lifetime("--object-width-mm", str(profile_object_width_mm("emulated")))


def cli_json(capsys, *argv: str) -> tuple[int, dict]:
    code = main([*argv, "--json"])
    return code, json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_the_emulated_profile_is_a_real_cell_around_the_twin_cube():
    profile = load_profile("emulated")
    assert profile.kind == "real" and profile.camera.source == "url"
    assert profile.arm.host == "127.0.0.2"
    assert (profile.gripper.host, profile.gripper.port) == ("127.0.0.1", 5020)
    assert profile.camera.device == "http://127.0.0.2:8081/wrist.mjpg"
    assert profile_object_width_mm("emulated") == CUBE_WIDTH_MM == profile.trials.object_width_mm
    sim = load_profile("sim")
    for section in ("scene", "motion", "safety", "teach", "collect", "controller"):
        assert getattr(profile, section) == getattr(sim, section), f"[{section}] differs from the twin's"
    # only the address differs, and the servo loop runs in its own process as on the real cell
    assert profile.arm.servo_process and not sim.arm.servo_process
    assert dataclasses.replace(profile.arm, host=sim.arm.host, servo_process=False) == sim.arm
    for key in ("width_px", "height_px", "fps", "hfov_deg", "mount_offset_m", "mount_tilt_deg"):
        assert getattr(profile.camera, key) == getattr(sim.camera, key), f"camera.{key} differs"


def test_open_cell_names_a_missing_device_and_closes_what_it_opened(ur_emulator, rg6_emulator, tmp_path):
    path = emulated_profile_path(tmp_path, ur_emulator.host, rg6_emulator.port)
    good = load_profile(path)
    port = closed_port()
    no_gripper = dataclasses.replace(good, gripper=dataclasses.replace(good.gripper, port=port))
    with pytest.raises(HardwareError) as failed:
        open_cell(no_gripper)
    assert f"the gripper (RG6 at 127.0.0.1:{port} unit 65) did not connect" in str(failed.value)
    # the arm it had connected was closed: its RTDE registers are free for the next cell
    cell = open_cell(good)
    try:
        assert cell.kind == "real" and cell.twin is None and isinstance(cell.clock, MonotonicClock)
        assert cell.arm.read_state().motion_allowed and cell.gripper.read_state().width_mm > 0
        assert cell.camera.wait_newer(0, 5.0).image.shape == (480, 640, 3)
    finally:
        cell.close()


def test_opencv_opens_the_emulator_camera_stream_as_a_camera_device(ur_emulator):
    url = ur_emulator.camera_url
    assert url == f"http://{ur_emulator.host}:8081/wrist.mjpg"
    capture = cv2.VideoCapture(url, cv2.CAP_FFMPEG)
    try:
        assert capture.isOpened(), f"OpenCV's FFMPEG backend did not open {url}"
        images = [capture.read() for _ in range(3)]
    finally:
        capture.release()
    assert all(ok and image.shape == (480, 640, 3) for ok, image in images)
    blue, red = (float(images[-1][1][..., c].mean()) for c in (0, 2))  # OpenCV gives BGR
    assert blue > red + 40
    with pytest.raises(urllib.error.HTTPError) as answer:
        urllib.request.urlopen(url.replace("wrist.mjpg", "other.mjpg"), timeout=5)
    assert answer.value.code == 404 and "/wrist.mjpg" in answer.value.read().decode()


def test_teach_collect_and_check_through_the_real_drivers(ur_emulator, rg6_emulator, tmp_path, capsys):
    profile = str(emulated_profile_path(tmp_path, ur_emulator.host, rg6_emulator.port))
    data = str(tmp_path / "data")
    code, taught = cli_json(capsys, "teach", "--profile", profile, "--object", "cube", "--data-root", data)
    assert code == 0 and taught["method"] == "current-pose"
    home = np.array(ur_emulator.state()["tcp_pose"])
    assert np.allclose(taught["pose_in_base"][:3], home[:3], atol=1e-3)  # the emulator's twin at home

    out = tmp_path / "run"
    argv = ["collect", "--profile", profile, "--object", "cube", "--family", "planar",
            "--samples", str(SAMPLES), "--data-root", data, "--out", str(out)]  # fmt: skip
    for _ in range(RESUMES):
        code, result = cli_json(capsys, *argv)
        load_stop = any(stop in result.get("error", "") for stop in LOAD_STOPS)
        if code == 0 or not load_stop:
            break
        argv = ["collect", "--resume", str(out), "--data-root", data]
    if code != 0 and load_stop:
        pytest.skip(f"machine too loaded for 500 Hz streaming ({RESUMES} resumes): {result['error']}")
    assert code == 0 and result["ok"] and result["samples"] == SAMPLES, result

    code, check = cli_json(capsys, "dataset", "check", str(out))
    assert code == 0 and check["ok"] and check["samples"] == SAMPLES and check["problems"] == [], check
    dataset = open_dataset(out)
    assert dataset.meta["cell_kind"] == "real" and dataset.meta["profile_name"] == "emulated"
    t = dataset.labels["t_xyz_m"]
    assert np.all(np.abs(t[:, :2]) <= 0.05 + 1e-3) and np.all(np.abs(t[:, 2]) < 1e-3)  # planar: P0's height
    frames = [row["frame_timestamp_s"] for row in dataset.rows]
    assert np.all(np.diff(frames) > 0)
    image = dataset.image(0).astype(float)
    assert image[..., 2].mean() > image[..., 0].mean() + 40  # the twin's blue table, through JPEG and HTTP
