"""A camera relay for the twin: control loops read frames, they never render one.

``TwinCamera.latest()`` renders a frame in the *calling* thread when its newest frame is more than two
frame intervals old. On the real-time clock under load that happens to a control loop now and then,
and the first render in a thread also creates that thread's EGL context: 130-150 ms on this 2-core CPU
machine, far past the motion core's 50 ms watchdog (a collection then stopped within its first cycles).
The relay's own thread waits for each new frame (``wait_newer`` never renders) and keeps the newest;
``latest`` and ``wait_newer`` of the relay only hand that frame over. Frames pass through unchanged
(same image, capture timestamp and sequence number), so labels and ages mean what they meant.
"""

from __future__ import annotations

import logging
import threading

from app.errors import HardwareError
from app.hw.contracts import Camera, Frame

log = logging.getLogger(__name__)

WAIT_SLICE_S = 0.5  # the relay thread rechecks for close this often while no frame comes
FIRST_FRAME_TIMEOUT_S = 5.0


class FrameRelay:
    """Implements ``app.hw.contracts.Camera`` on top of another camera, from its own thread."""

    def __init__(self, camera: Camera) -> None:
        self._camera = camera
        self.width_px = camera.width_px
        self.height_px = camera.height_px
        self._cond = threading.Condition()
        self._latest: Frame | None = None
        self._closed = False
        self.error: str = ""  # why the last wait for a frame failed, empty while frames come
        self._thread = threading.Thread(target=self._run, name="frame-relay", daemon=True)
        self._thread.start()

    def latest(self) -> Frame | None:
        self._check_open()
        if self._latest is None:  # only before the first frame: wait for it rather than render
            with self._cond:
                self._cond.wait_for(lambda: self._latest is not None or self._closed, FIRST_FRAME_TIMEOUT_S)
        return self._latest

    def wait_newer(self, seq: int, timeout_s: float) -> Frame:
        self._check_open()
        with self._cond:
            ok = self._cond.wait_for(
                lambda: self._closed or (self._latest is not None and self._latest.seq > seq), timeout_s
            )
        latest = self._latest
        if not ok or self._closed or latest is None:
            why = f" ({self.error})" if self.error else ""
            raise HardwareError(
                f"no camera frame newer than #{seq} within {timeout_s:.2f} s{why}: the camera is closed or "
                "the CPU cannot keep up; check camera.fps and the machine load"
            )
        return latest

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._camera.close()

    def _run(self) -> None:
        seq = -1
        while not self._closed:
            try:
                frame = self._camera.latest() if seq < 0 else self._camera.wait_newer(seq, WAIT_SLICE_S)
            except HardwareError as exc:
                if self._closed:
                    return
                if self.error != str(exc):
                    log.debug("frame relay: %s", exc)
                self.error = str(exc)
                continue
            if frame is None:
                continue
            self.error = ""
            seq = frame.seq
            with self._cond:
                self._latest = frame
                self._cond.notify_all()

    def _check_open(self) -> None:
        if self._closed:
            raise HardwareError("the camera is closed: build the cell again to read it")
