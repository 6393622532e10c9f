"""The UR emulator's wrist camera: the twin backend's scene rendered at the arm's current joints and served
as an MJPEG stream (``camera_stream``), so an emulated real cell has a camera the real driver can open.

The producer thread copies the joints under the physics lock (the controller cycle steps physics at 500 Hz)
and renders outside it in its own EGL context, so rendering never holds up a controller cycle.
"""

from __future__ import annotations

import logging

import numpy as np

from app.sim.emulators.camera_stream import MjpegStreamServer
from app.sim.twin_camera import FrameRenderer

log = logging.getLogger(__name__)

DEFAULT_CAMERA_PORT = 8081


class TwinWristFrames:
    """Renders the twin's wrist camera at ``size_px`` (width, height) from the physics state now."""

    def __init__(self, twin_cell, size_px: tuple[int, int], noise_std: float = 0.0, seed: int = 0) -> None:
        physics = twin_cell.physics
        self._physics = physics
        self.size_px = (int(size_px[0]), int(size_px[1]))
        self._renderer = FrameRenderer(physics.model, physics.idx.camera, self.size_px, noise_std, seed)

    def render_rgb(self) -> np.ndarray:
        with self._physics.lock:
            qpos = self._physics.data.qpos.copy()
        return self._renderer.render(qpos)

    def release_thread(self) -> None:
        """Free the calling thread's EGL context (call it in the thread that rendered)."""
        self._renderer.release_thread()

    def close(self) -> None:
        self._renderer.close()


def start_twin_camera(
    twin_cell, address: str, port: int, fps: float, size_px: tuple[int, int], noise_std: float = 0.0
) -> tuple[MjpegStreamServer, TwinWristFrames]:
    """Bind and start the stream of the twin's wrist camera; ConfigError when the port is taken."""
    frames = TwinWristFrames(twin_cell, size_px, noise_std)
    server = MjpegStreamServer(
        address, port, fps, frames.render_rgb, on_producer_exit=frames.release_thread
    ).bind()
    return server.start(), frames


def parse_size(text: str) -> tuple[int, int]:
    """``640x480`` -> (640, 480); ValueError otherwise."""
    width, sep, height = text.lower().partition("x")
    if not sep or not width.isdigit() or not height.isdigit() or not (16 <= int(width) <= 4096):
        raise ValueError(f"camera size {text!r} must look like 640x480 (16..4096 px)")
    if not 16 <= int(height) <= 4096:
        raise ValueError(f"camera size {text!r} must look like 640x480 (16..4096 px)")
    return int(width), int(height)
