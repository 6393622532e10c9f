"""Dry runs of a real profile on the twin (``teach|collect|trials --twin``, issue #17 item 4): nothing of
the real cell connects, the report names what the safety filter refuses, and a clean run reports none."""

from __future__ import annotations

import contextlib
import importlib.abc
import io
import json
import shutil
import socket
import sys
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.config import load_profile
from app.control.p0 import make_p0, pregrasp_pose_above
from app.errors import HardwareError
from app.workflows.p0_store import p0_path, read_p0_file, save_p0

REPO = Path(__file__).resolve().parents[1]
REAL = REPO / "profiles" / "real.toml"
VENDOR = ("rtde_control", "rtde_receive", "rtde_io", "pymodbus")
CUBE_ON_TABLE = np.array([-0.45, -0.1, 0.025, 0.0, 0.0, 0.0])  # the twin's cube at its default place


@pytest.fixture(autouse=True)
def _egl(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")


def real_p0(data_root: Path, pregrasp_m: float = 0.16) -> Path:
    """A P0 "taught on the real cell": above the cube's place, no joints recorded (current-pose)."""
    pose = pregrasp_pose_above(CUBE_ON_TABLE, pregrasp_m)
    return save_p0(data_root, make_p0("cube", pose, 0.12, 100.0, profile_name="real"))


def doctored(tmp_path: Path, old: str, new: str) -> Path:
    text = REAL.read_text()
    assert old in text
    path = tmp_path / "my_cell.toml"
    path.write_text(text.replace(old, new))
    return path


def cli(*argv: str) -> tuple[int, dict]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([*argv, "--json"])
    return code, json.loads(out.getvalue().strip().splitlines()[-1])


class _VendorTripwire(importlib.abc.MetaPathFinder):
    """Records (and refuses) every import of the robot and gripper SDKs."""

    def __init__(self) -> None:
        self.seen: list[str] = []

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in VENDOR:
            self.seen.append(name)
            raise ImportError(f"a dry run imported {name}")
        return None


def _refuse(drivers: list[str], device: str) -> None:
    drivers.append(device)
    raise HardwareError(f"test: the {device} of the real cell must not be reached")


@pytest.fixture
def no_real_cell(monkeypatch):
    """Every address a socket connects to, and every SDK import or driver built, recorded."""
    addresses: list = []
    real_connect, real_create = socket.socket.connect, socket.create_connection

    def connect(self, address):
        addresses.append(address)
        return real_connect(self, address)

    def create_connection(address, *args, **kwargs):
        addresses.append(address)
        return real_create(address, *args, **kwargs)

    monkeypatch.setattr(socket.socket, "connect", connect)
    monkeypatch.setattr(socket, "create_connection", create_connection)
    # the drivers and their SDKs unloaded, so a dry run that reached them would import them anew
    for name in [m for m in sys.modules if m.split(".")[0] in VENDOR or m in ("app.hw.ur5e", "app.hw.rg6")]:
        monkeypatch.delitem(sys.modules, name)
    tripwire = _VendorTripwire()
    monkeypatch.setattr(sys, "meta_path", [tripwire, *sys.meta_path])
    drivers: list[str] = []
    from app import cell_factory

    for device in cell_factory.REAL_DEVICES:
        monkeypatch.setitem(cell_factory._CONNECT, device, lambda profile, _d=device: _refuse(drivers, _d))
    return addresses, tripwire, drivers


def test_the_tripwire_sees_the_real_cell_without_twin(tmp_path, no_real_cell):
    drivers = no_real_cell[2]
    code, report = cli("teach", "--profile", str(REAL), "--object", "cube", "--data-root", str(tmp_path))
    assert code == 2 and drivers == ["arm"] and "must not be reached" in report["error"]


def test_twin_of_keeps_the_real_geometry_and_places_the_object_under_p0(tmp_path):
    from app.workflows.dry_run import twin_notes, twin_of

    real = load_profile(
        doctored(tmp_path, "tcp_offset_m = [0.0, 0.0, 0.2]", "tcp_offset_m = [0.0, 0.0, 0.21]")
    )
    p0 = read_p0_file(real_p0(tmp_path / "data"))
    twin = twin_of(real, p0, "cube")
    assert (real.kind, twin.kind, twin.camera.source) == ("real", "sim", "twin")
    assert twin.arm.tcp_offset_m == (0.0, 0.0, 0.21) and twin.safety == real.safety
    assert twin.motion == real.motion and twin.controller == real.controller and twin.trials == real.trials
    assert twin.scene.object_xy_m == pytest.approx((-0.45, -0.1))
    notes = " ".join(twin_notes(real, "mug"))
    assert "arm.host" in notes and "servo_lookahead_s" in notes and "camera.mount_offset_m" in notes
    assert "no 'mug'" in notes


def test_a_clean_collection_dry_run_reports_no_violation_and_writes_its_files(tmp_path, no_real_cell):
    addresses, tripwire, drivers = no_real_cell
    data = tmp_path / "data"
    real_p0(data)
    before = p0_path(data, "cube").read_bytes()
    code, report = cli(
        "collect", "--profile", str(REAL), "--object", "cube", "--family", "cone", "--samples", "12",
        "--data-root", str(data), "--twin",
    )  # fmt: skip
    assert code == 0 and report["ok"], report["problems"]
    assert report["box"]["refused"] == 0 and report["planned"]["outside_box_count"] == 0
    assert report["reach"]["ik_failures"] == 0 and report["table_contacts"]["periods"] == 0
    assert report["setpoints"] > 0 and report["duration_cell_s"] > 0
    assert report["result"]["samples"] == 12 and "real cell's P0" in report["p0"]["source"]
    assert set(report["singularity"]) >= {"wrist_sin_q5", "elbow_sin_q3", "shoulder_margin_m"}
    assert Path(report["files"]["report"]).is_file() and Path(report["files"]["plot"]).stat().st_size > 1000
    assert p0_path(data, "cube").read_bytes() == before  # the real P0 is only read
    assert not (data / "datasets").exists()  # the dataset lies in the dry run's folder
    assert addresses == [] and tripwire.seen == [] and drivers == []


def test_a_box_too_small_for_the_collection_region_is_reported(tmp_path, no_real_cell):
    addresses, tripwire, drivers = no_real_cell
    data = tmp_path / "data"
    real_p0(data)
    # the cone starts up to 9 cm above P0 (z 0.185 m): a box top at 0.2 m leaves the highest ones out
    profile = doctored(tmp_path, "workspace_max_m = [0.7, 0.7, 0.7]", "workspace_max_m = [0.7, 0.7, 0.2]")
    code, report = cli(
        "collect", "--profile", str(profile), "--object", "cube", "--family", "cone", "--samples", "12",
        "--data-root", str(data), "--twin",
    )  # fmt: skip
    assert code == 1 and not report["ok"]
    planned = report["planned"]
    assert planned["outside_box_count"] > 0 and all(o["tcp"][2] > 0.2 for o in planned["outside_box"])
    assert "outside the safety box" in report["error"]  # the collection refused the region, as on the cell
    assert any("planned poses outside the safety box" in p for p in report["problems"])
    assert addresses == [] and tripwire.seen == [] and drivers == []


def test_teach_dry_run_checks_p0_and_the_grasp_below_it(tmp_path, no_real_cell):
    addresses, tripwire, drivers = no_real_cell
    data = tmp_path / "data"
    real_p0(data, pregrasp_m=0.12)  # grasp 12 cm lower: 2.5 cm above the table, under real.toml's floor
    code, report = cli(
        "teach", "--profile", str(REAL), "--object", "cube", "--data-root", str(data), "--twin"
    )
    assert code == 1
    assert [o["pose"] for o in report["planned"]["outside_box"]] == ["grasp"]
    taught = read_p0_file(Path(report["result"]["p0_file"]))
    assert np.allclose(taught.pose[:3], read_p0_file(p0_path(data, "cube")).pose[:3], atol=2e-3)
    assert addresses == [] and tripwire.seen == [] and drivers == []


@pytest.mark.slow
def test_blind_trials_dry_run_reports_the_refused_descent(tmp_path, no_real_cell):
    addresses, tripwire, drivers = no_real_cell
    data = tmp_path / "data"
    real_p0(data, pregrasp_m=0.12)
    code, report = cli(
        "trials", "--profile", str(REAL), "--object", "cube", "--n", "1", "--blind",
        "--data-root", str(data), "--models-root", str(REPO / "models"), "--twin",
    )  # fmt: skip
    assert code == 1 and report["box"]["refused"] > 0
    assert all("min_tcp_height_m" in r["why"] for r in report["box"]["refusals"])
    assert "descent_refused" in report["outcome"]
    assert addresses == [] and tripwire.seen == [] and drivers == []


def test_the_twin_profile_is_a_copy_the_real_cell_is_untouched(tmp_path):
    copy = tmp_path / "real.toml"
    shutil.copy(REAL, copy)
    from app.workflows.dry_run import twin_of

    real = load_profile(copy)
    twin_of(real)
    assert load_profile(copy).kind == "real" and real.kind == "real"
