"""Pieces of the TUI without the app: the half-block camera renderer, the jog targets, the job board and
the stop latch (on the real twin arm)."""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from rich.color import Color

from app.geometry import pose_to_matrix, rotvec_to_matrix, yaw_of
from app.ui.cellbuild import realtime_profile
from app.ui.jobs import JobBoard, JobBusyError
from app.ui.session import jog_target
from app.ui.widgets.camera_view import UPPER_HALF, downsample, fit_grid, halfblock_lines, halfblock_text


def test_halfblock_draws_two_pixel_rows_per_line():
    image = np.zeros((4, 2, 3), dtype=np.uint8)
    image[0] = (255, 0, 0)  # red, blue, green, white rows
    image[1] = (0, 0, 255)
    image[2] = (0, 255, 0)
    image[3] = (255, 255, 255)
    lines = halfblock_lines(image, cols=2, rows=2)
    assert [len(line) for line in lines] == [2, 2]
    top = lines[0][0]
    assert top.text == UPPER_HALF
    assert top.style.color == Color.from_rgb(255, 0, 0) and top.style.bgcolor == Color.from_rgb(0, 0, 255)
    bottom = lines[1][1].style
    assert bottom.color == Color.from_rgb(0, 255, 0) and bottom.bgcolor == Color.from_rgb(255, 255, 255)
    text = halfblock_text(image, 2, 2)
    assert text.plain == f"{UPPER_HALF * 2}\n{UPPER_HALF * 2}"


def test_downsample_averages_blocks_and_keeps_a_same_size_image():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    assert np.array_equal(downsample(image, 160, 120), image)
    small = downsample(image, 4, 3)
    assert small.shape == (3, 4, 3)
    assert np.allclose(small[0, 0], image[:40, :40].reshape(-1, 3).mean(0), atol=0.5)
    assert downsample(image, 320, 240).shape == (240, 320, 3)  # enlarging repeats pixels


def test_fit_grid_keeps_the_aspect_ratio():
    cols, rows = fit_grid(160, 120, 200, 30)  # limited by height: 30 rows = 60 pixel rows
    assert rows == 30 and cols == 80
    cols, rows = fit_grid(160, 120, 40, 100)  # limited by width
    assert cols == 40 and rows == 15
    assert fit_grid(160, 120, 0, 10) == (0, 0)


def test_jog_targets_move_one_axis_or_turn_about_base_z():
    pose = np.array([-0.45, -0.1, 0.275, np.pi, 0.0, 0.0])  # tool down
    moved = jog_target(pose, "z", -0.01)
    assert np.allclose(moved[:3], [-0.45, -0.1, 0.265]) and np.allclose(
        pose_to_matrix(moved)[:3, :3], pose_to_matrix(pose)[:3, :3]
    )
    turned = jog_target(pose, "yaw", np.radians(5))
    assert np.allclose(turned[:3], pose[:3])
    dyaw = yaw_of(rotvec_to_matrix(turned[3:])) - yaw_of(rotvec_to_matrix(pose[3:]))
    assert np.degrees(dyaw) == pytest.approx(5.0)
    with pytest.raises(Exception, match="unknown jog axis"):
        jog_target(pose, "w", 0.01)


def test_job_board_runs_one_job_at_a_time_and_keeps_the_stop():
    stop = threading.Event()
    board = JobBoard(stop)
    with board.run("collect", motion=True) as job:
        with pytest.raises(JobBusyError, match="collect is running"):
            board.begin("jog", motion=True)
        stop.set()
    assert job.status == "stopped" and board.current() is None
    assert stop.is_set()  # only the operator's next action clears it, never the board
    with pytest.raises(RuntimeError), board.run("train", motion=False):
        raise RuntimeError("diverged")
    assert board.last().status == "failed" and board.last().error == "diverged"
    assert board.last_of("collect") is job


def test_stop_latch_drops_setpoints_after_a_halt(sim_profile):
    from app.ui.cellbuild import build_session_cell

    stop = threading.Event()
    sc = build_session_cell(realtime_profile(sim_profile), stop)
    try:
        gate, arm = sc.gate, sc.cell.truth.arm
        pose = np.array(gate.read_state().tcp_pose_in_base)
        gate.servo_tcp(pose)
        assert gate.commands_sent == 1
        gate.halt()
        goal = arm.joint_goal_rad
        target = pose.copy()
        target[2] += 0.001
        gate.servo_tcp(target)
        assert gate.commands_sent == 1 and gate.commands_dropped == 1
        assert np.array_equal(arm.joint_goal_rad, goal)
        assert stop.is_set() and gate.last_halt_state is not None
        stop.clear()
        gate.servo_tcp(target)
        assert gate.commands_sent == 2 and not np.array_equal(arm.joint_goal_rad, goal)
    finally:
        sc.close()
    assert sc.links["arm"].state == "closed"


def test_a_twin_job_for_another_object_than_the_twin_shows_is_refused():
    from types import SimpleNamespace

    from app.errors import ConfigError
    from app.workflows.cells import require_shown_object

    twin_cell = SimpleNamespace(truth=SimpleNamespace(object_name="cube"))
    require_shown_object(twin_cell, "cube")  # the object it shows: fine
    with pytest.raises(ConfigError, match=r"the twin shows the cube, not 'prism'.*tui --object prism"):
        require_shown_object(twin_cell, "prism")
    require_shown_object(SimpleNamespace(truth=None), "prism")  # the real cell: any object
