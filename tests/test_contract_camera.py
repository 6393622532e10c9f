"""The ``Camera`` contract, one suite over the twin camera and the real camera driver on the emulated stream.

``real`` is ``OpenCvCamera`` with ``camera.source = "url"``: OpenCV's FFMPEG backend reading the UR emulator's
wrist camera, the twin scene rendered in the emulator process and served as MJPEG over HTTP. "Nothing
comes" is, on the emulator, its stream paused; on the twin's fast clock, a wait shorter than a frame.
"""

from __future__ import annotations

import dataclasses
from contextlib import contextmanager

import numpy as np
import pytest
from helpers_contract import SIM_PROFILE, Rig, ur_emulator_lifetime

from app.cell_factory import MonotonicClock
from app.config import load_profile
from app.errors import HardwareError
from app.hw.contracts import Camera, Frame

pytestmark = pytest.mark.timeout(120)

SIZE_PX = (320, 240)  # the emulator serves and the twin renders this size (cheaper than 640x480)


@pytest.fixture(scope="module", params=["twin", "real"])
def camera_rig(request):
    profile = load_profile(SIM_PROFILE)
    camera_cfg = dataclasses.replace(profile.camera, width_px=SIZE_PX[0], height_px=SIZE_PX[1])
    profile = dataclasses.replace(profile, camera=camera_cfg)
    if request.param == "twin":
        from app.sim import build_twin_cell

        twin = build_twin_cell(profile)
        yield Rig("twin", twin.camera, twin.clock, twin=twin)
        twin.close()
        return
    from app.hw.opencv_camera import OpenCvCamera

    for emulator in ur_emulator_lifetime(camera=True, camera_size_px=SIZE_PX):
        cfg = dataclasses.replace(camera_cfg, source="url", device=emulator.camera_url)
        with OpenCvCamera(cfg) as camera:
            yield Rig("real", camera, MonotonicClock(), emulator=emulator)


@contextmanager
def nothing_comes(rig: Rig):
    """Yields a timeout within which no new frame can arrive; frames flow again afterwards."""
    camera = rig.device
    if rig.kind == "twin":  # right after a tick, the next frame is a whole interval away
        camera.wait_newer(camera.latest().seq, 1.0)
        yield 0.5 / load_profile(SIM_PROFILE).camera.fps
        return
    rig.emulator.set_camera(False)
    try:
        rig.wait(0.3)  # a frame already on its way arrives meanwhile
        yield 0.5
    finally:
        rig.emulator.set_camera(True)


def test_frames_are_rgb_snapshots_with_increasing_seq_and_time(camera_rig):
    camera = camera_rig.device
    assert isinstance(camera, Camera)
    frame = camera.wait_newer(0, 5.0)  # seq counts from 1: any frame
    frames = [frame]
    for _ in range(6):
        frames.append(camera.wait_newer(frames[-1].seq, 2.0))
    assert all(isinstance(f, Frame) for f in frames)
    assert np.all(np.diff([f.seq for f in frames]) > 0)
    assert np.all(np.diff([f.timestamp_s for f in frames]) > 0)
    assert abs(frames[-1].timestamp_s - camera_rig.clock.now()) < 0.5  # stamped on the cell clock
    image = frames[-1].image
    assert image.shape == (SIZE_PX[1], SIZE_PX[0], 3) and image.dtype == np.uint8
    assert (camera.width_px, camera.height_px) == SIZE_PX
    with pytest.raises(ValueError):
        image[0, 0, 0] = 0  # shared by every consumer: read-only
    r, g, b = (float(image[..., c].mean()) for c in range(3))
    assert b > r + 40 and b > g + 40, "the wrist camera should see the blue table (RGB order)"
    assert camera.latest().seq >= frames[-1].seq


def test_wait_newer_times_out_with_a_hardware_error_when_nothing_comes(camera_rig):
    camera = camera_rig.device
    with nothing_comes(camera_rig) as timeout_s:
        seq = camera.latest().seq
        with pytest.raises(HardwareError, match="no camera frame newer than"):
            camera.wait_newer(seq, timeout_s)
    assert camera.wait_newer(seq, 10.0).seq > seq  # and frames come again
