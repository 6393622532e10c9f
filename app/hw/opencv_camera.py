"""The cell's camera over OpenCV (``app.hw.contracts.Camera``) with a latest-frame grabber thread.

The source is what ``camera.source`` names (``app.hw.camera_sources``): ``"usb"`` a V4L2 device, ``"url"``
an MJPEG stream over HTTP (an IP camera, the UR emulator's wrist camera), ``"file"`` a video file or an
image folder standing in.

Camera stacks queue frames, so a reader slower than the camera gets old images; one daemon thread owns
the capture, grabs without pause, stamps each frame with ``time.monotonic()`` right after the grab and
keeps only the newest (OpenCV issue #13145). The stamp is the grab time less ``camera.latency_s`` (the
delay from exposure to the grab, ``doctor --camera-latency``), so labels and the servo see when the
image was taken. A V4L2 camera gets the profile's controls when it opens: ``health().controls`` holds
what it read back. Consumers read ``latest()`` or block in ``wait_newer``.
``max_failed_grabs`` failures in a row mark the camera unhealthy (logged, in ``health()``) and start
reopen attempts.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Any

import cv2

from app.config.schema import CameraConfig
from app.errors import HardwareError
from app.hw.camera_guard import FrameGuard
from app.hw.camera_sources import ControlReading, make_source
from app.hw.contracts import Frame

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CameraHealth:
    healthy: bool
    frames: int  # captured since open
    failed_grabs_in_row: int
    reopen_attempts: int
    reason: str  # why it is unhealthy, "" when healthy
    source: str
    mode: str  # the mode actually delivered (read back from the device)
    controls: tuple[ControlReading, ...] = ()  # focus, exposure, ... as read back at the last open


class OpenCvCamera:
    """``Camera`` over OpenCV; ``open()`` starts it (the constructor touches no device)."""

    def __init__(
        self,
        camera_cfg: CameraConfig,
        *,
        loop: bool = True,
        max_failed_grabs: int = 5,
        reopen_interval_s: float = 0.5,
        capture: Any = cv2.VideoCapture,
    ) -> None:
        """``capture`` builds a V4L2 camera's capture: ``cv2.VideoCapture``, or a stand-in backend."""
        self.cfg = camera_cfg
        self.width_px = camera_cfg.width_px
        self.height_px = camera_cfg.height_px
        self.max_failed_grabs = max_failed_grabs
        self.reopen_interval_s = reopen_interval_s
        self.guard = FrameGuard(camera_cfg.max_frame_age_s)
        self._stop = threading.Event()
        self._latency_s = float(camera_cfg.latency_s)
        self._source = make_source(camera_cfg, self._stop, loop, capture)
        self._cond = threading.Condition()
        self._frame: Frame | None = None
        self._seq = 0
        self._failures = 0
        self._reopens = 0
        self._reason = ""
        self._source_open = False
        self._thread: threading.Thread | None = None

    # --- lifecycle --------------------------------------------------------------------------------------

    def open(self) -> OpenCvCamera:
        """Open the source (HardwareError if it cannot be opened) and start the grabber thread."""
        if self._thread is not None:
            return self
        self._source.open()
        self._source_open = True
        self.width_px, self.height_px = self._source.size_px
        log.info("camera open: %s, %s", self._source.description, self._source.mode)
        self._thread = threading.Thread(target=self._run, name="camera-grabber", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._source.close()
        with self._cond:
            self._cond.notify_all()

    def __enter__(self) -> OpenCvCamera:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # --- consumers --------------------------------------------------------------------------------------

    def latest(self) -> Frame | None:
        with self._cond:
            return self._frame

    def wait_newer(self, seq: int, timeout_s: float) -> Frame:
        """The first frame with ``frame.seq > seq``; HardwareError on timeout or a source that ended."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._frame is None or self._frame.seq <= seq:
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self._source.ended or self._stop.is_set():
                    raise HardwareError(self._no_frame_message(seq, timeout_s))
                self._cond.wait(remaining)
            return self._frame

    def latest_fresh(self, now_s: float | None = None) -> Frame:
        """The newest frame if younger than ``camera.max_frame_age_s``, else ``StaleFrameError``."""
        return self.guard.check(self.latest(), time.monotonic() if now_s is None else now_s)

    def health(self) -> CameraHealth:
        with self._cond:
            return CameraHealth(
                healthy=self._reason == "" and self._thread is not None,
                frames=self._seq,
                failed_grabs_in_row=self._failures,
                reopen_attempts=self._reopens,
                reason=self._reason or ("" if self._thread is not None else "not open"),
                source=self._source.description,
                mode=self._source.mode,
                controls=self._source.controls,
            )

    def _no_frame_message(self, seq: int, timeout_s: float) -> str:
        if self._stop.is_set() or self._thread is None:
            return f"camera {self._source.description} is not open: call open() before waiting for frames"
        state = f"camera unhealthy: {self._reason}" if self._reason else "camera reports healthy"
        return (
            f"no camera frame newer than seq {seq} within {timeout_s:g} s from {self._source.description} "
            f"({state}): check the camera connection"
        )

    # --- grabber thread ---------------------------------------------------------------------------------

    def _run(self) -> None:
        while not self._stop.is_set():
            if not self._source_open:
                self._try_reopen()
                continue
            grabbed = self._source.grab()
            # right after the grab, less the exposure-to-grab delay: the capture instant on the cell clock
            captured_s = time.monotonic() - self._latency_s
            image = self._source.retrieve() if grabbed else None
            if image is None:
                self._on_failure()
                continue
            rgb = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
            rgb.setflags(write=False)  # shared by every consumer of this frame
            with self._cond:
                self._seq += 1
                self._frame = Frame(image=rgb, timestamp_s=captured_s, seq=self._seq)
                if self._reason:
                    log.info("camera %s delivers frames again", self._source.description)
                self._failures, self._reason = 0, ""
                self._cond.notify_all()

    def _on_failure(self) -> None:
        if self._stop.is_set():
            return
        with self._cond:
            self._failures += 1
            lost = self._failures >= self.max_failed_grabs and not self._reason
            if lost:
                self._reason = (
                    f"{self._source.description} ended (loop off)"
                    if self._source.ended
                    else f"{self._failures} grabs in a row failed on {self._source.description}"
                )
                log.error("camera lost: %s", self._reason)
            self._cond.notify_all()
        if self._source.ended:
            self._stop.wait(0.1)  # nothing more will come; reopening would replay the file
        elif self._failures >= self.max_failed_grabs:
            self._source.close()
            self._source_open = False
        else:
            self._stop.wait(0.01)  # a device that fails at once must not spin the CPU

    def _try_reopen(self) -> None:
        if self._stop.wait(self.reopen_interval_s):
            return
        self._reopens += 1
        try:
            self._source.open()
        except HardwareError as exc:
            log.warning("camera reopen attempt %d failed: %s", self._reopens, exc)
            return
        self._source_open = True
        log.info("camera reopened after %d attempt(s): %s", self._reopens, self._source.mode)
