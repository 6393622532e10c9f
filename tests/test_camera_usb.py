"""OpenCvCamera with file and folder sources standing in for the device: newest-frame grabber, stale frames,
camera loss and recovery."""

from __future__ import annotations

import itertools
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.config.schema import CameraConfig
from app.errors import ConfigError, HardwareError
from app.hw.camera_guard import FrameGuard, StaleFrameError
from app.hw.contracts import Camera, Frame
from app.hw.opencv_camera import OpenCvCamera

SIZE = (64, 48)  # small frames keep the tests fast; the real mode is 640x480


def gray_level(i: int) -> int:
    return (20 * i + 10) % 250


def write_folder(folder: Path, count: int) -> Path:
    folder.mkdir()
    for i in range(count):
        image = np.full((SIZE[1], SIZE[0], 3), gray_level(i), np.uint8)
        image[:, :, 2] = 200  # BGR red channel: checks the RGB conversion
        cv2.imwrite(str(folder / f"frame_{i:03d}.png"), image)
    return folder


def write_video(path: Path, count: int) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, SIZE)
    assert writer.isOpened()
    for i in range(count):
        writer.write(np.full((SIZE[1], SIZE[0], 3), gray_level(i), np.uint8))
    writer.release()
    return path


def camera(device: Path, fps: float = 50.0, **kwargs) -> OpenCvCamera:
    cfg = CameraConfig(source="file", device=str(device), fps=fps, max_frame_age_s=0.2)
    return OpenCvCamera(cfg, **kwargs)


def wait_until(predicate, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def collect(cam: OpenCvCamera, count: int) -> list[Frame]:
    frames, seq = [], 0
    for _ in range(count):
        frame = cam.wait_newer(seq, timeout_s=5.0)
        frames.append(frame)
        seq = frame.seq
    return frames


def test_folder_source_delivers_rgb_frames_in_order(tmp_path):
    with camera(write_folder(tmp_path / "imgs", 6), loop=True) as cam:
        assert isinstance(cam, Camera)
        assert (cam.width_px, cam.height_px) == SIZE
        frames = collect(cam, 9)
    seqs = [f.seq for f in frames]
    assert all(b > a for a, b in itertools.pairwise(seqs))
    stamps = [f.timestamp_s for f in frames]
    assert all(b > a for a, b in itertools.pairwise(stamps))
    first = frames[0].image
    assert first.shape == (SIZE[1], SIZE[0], 3) and first.dtype == np.uint8
    assert first[0, 0, 0] == 200  # red first: RGB
    assert not first.flags.writeable
    # File order, and the loop wraps after the 6th image (seq n shows image (n-1) mod 6).
    for f in frames:
        assert int(f.image[0, 0, 1]) == gray_level((f.seq - 1) % 6)


def test_video_file_loops_or_ends_and_reports_the_end(tmp_path):
    video = write_video(tmp_path / "clip.avi", 5)
    with camera(video, loop=True) as cam:
        assert collect(cam, 8)[-1].seq >= 8  # more frames than the file holds
    with camera(video, loop=False, max_failed_grabs=1) as cam:
        frames = collect(cam, 5)
        assert [f.seq for f in frames] == [1, 2, 3, 4, 5]
        with pytest.raises(HardwareError, match=r"no camera frame newer than seq 5 .* ended \(loop off\)"):
            cam.wait_newer(5, timeout_s=5.0)
        health = cam.health()
        assert not health.healthy and "ended (loop off)" in health.reason


def test_only_the_newest_frame_is_kept_for_a_slow_consumer(tmp_path):
    with camera(write_folder(tmp_path / "imgs", 4), fps=50.0) as cam:
        first = cam.wait_newer(0, timeout_s=5.0)
        time.sleep(0.3)  # a slow consumer: the frames in between are dropped, not queued
        newest = cam.wait_newer(first.seq, timeout_s=5.0)
        assert newest.seq > first.seq + 1
        assert cam.latest().seq >= newest.seq


def test_stale_frames_are_flagged_with_a_clear_message(tmp_path):
    with camera(write_folder(tmp_path / "imgs", 3)) as cam:
        frame = cam.wait_newer(0, timeout_s=5.0)
        assert cam.latest_fresh(now_s=frame.timestamp_s + 0.05) is frame
        with pytest.raises(
            StaleFrameError, match=r"camera frame is 350 ms old \(limit 200 ms\): visual control paused"
        ):
            cam.latest_fresh(now_s=frame.timestamp_s + 0.35)
        assert cam.guard.stale_count == 1


def test_frame_guard_without_frames_and_counts():
    guard = FrameGuard(0.1)
    with pytest.raises(StaleFrameError, match="no camera frame yet"):
        guard.check(None, 0.0)
    frame = Frame(image=np.zeros((2, 2, 3), np.uint8), timestamp_s=10.0, seq=1)
    assert guard.check(frame, 10.1) is frame
    assert not guard.is_fresh(frame, 10.2)
    with pytest.raises(StaleFrameError) as info:
        guard.check(frame, 10.25)
    assert info.value.age_s == pytest.approx(0.25)
    assert (guard.passed_count, guard.stale_count) == (1, 2)


def test_camera_loss_is_reported_and_the_camera_recovers(tmp_path):
    folder = write_folder(tmp_path / "imgs", 4)
    with camera(folder, loop=True, max_failed_grabs=3, reopen_interval_s=0.05) as cam:
        cam.wait_newer(0, timeout_s=5.0)
        folder.rename(tmp_path / "unplugged")  # the reader can no longer get images
        assert wait_until(lambda: not cam.health().healthy)
        health = cam.health()
        assert "3 grabs in a row failed on image folder" in health.reason
        last_seq = cam.latest().seq
        with pytest.raises(HardwareError, match="camera unhealthy: 3 grabs in a row failed"):
            cam.wait_newer(last_seq + 1000, timeout_s=0.2)
        (tmp_path / "unplugged").rename(folder)  # plugged back in: a reopen attempt succeeds
        assert cam.wait_newer(last_seq, timeout_s=10.0).seq > last_seq
        health = cam.health()
        assert health.healthy and health.reopen_attempts >= 1


def test_open_errors_are_clear(tmp_path):
    with pytest.raises(HardwareError, match=r"cannot open the video file .*missing\.avi"):
        camera(tmp_path / "missing.avi").open()
    (tmp_path / "empty").mkdir()
    with pytest.raises(HardwareError, match="holds no images"):
        camera(tmp_path / "empty").open()
    with pytest.raises(ConfigError, match="OpenCvCamera handles 'usb' and 'file'"):
        OpenCvCamera(CameraConfig(source="twin"))
    closed = camera(tmp_path / "empty")
    with pytest.raises(HardwareError, match="not open: call open"):
        closed.wait_newer(0, timeout_s=0.01)


def test_usb_source_without_a_device_fails_cleanly():
    cam = OpenCvCamera(CameraConfig(source="usb", device="/dev/video_does_not_exist"))
    with pytest.raises(HardwareError, match="cannot open camera /dev/video_does_not_exist with V4L2"):
        cam.open()
