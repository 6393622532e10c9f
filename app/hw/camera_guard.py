"""Stale-frame guard: visual control must never act on an old image. Works with any ``Camera``."""

from __future__ import annotations

import logging

from app.errors import HardwareError
from app.hw.contracts import Frame

log = logging.getLogger(__name__)


class StaleFrameError(HardwareError):
    """The newest frame is older than ``camera.max_frame_age_s`` (or there is none): pause, do not act."""

    def __init__(self, message: str, age_s: float | None) -> None:
        super().__init__(message)
        self.age_s = age_s


class FrameGuard:
    """Passes fresh frames, raises ``StaleFrameError`` for stale ones and counts them."""

    def __init__(self, max_age_s: float) -> None:
        if max_age_s <= 0:
            raise ValueError(f"max_age_s must be > 0, got {max_age_s}")
        self.max_age_s = max_age_s
        self.stale_count = 0
        self.passed_count = 0
        self.last_age_s: float | None = None

    def is_fresh(self, frame: Frame | None, now_s: float) -> bool:
        return frame is not None and frame.age_s(now_s) <= self.max_age_s

    def check(self, frame: Frame | None, now_s: float) -> Frame:
        """The frame itself when fresh; otherwise ``StaleFrameError`` with the age and the limit."""
        limit_ms = self.max_age_s * 1000.0
        if frame is None:
            self.stale_count += 1
            raise StaleFrameError(
                f"no camera frame yet (limit {limit_ms:.0f} ms): visual control paused; "
                f"check camera.device and that the camera is streaming",
                None,
            )
        age_s = frame.age_s(now_s)
        self.last_age_s = age_s
        if age_s > self.max_age_s:
            self.stale_count += 1
            log.debug("stale frame %d: %.0f ms old", frame.seq, age_s * 1000.0)
            raise StaleFrameError(
                f"camera frame is {age_s * 1000.0:.0f} ms old (limit {limit_ms:.0f} ms): visual control "
                f"paused; check the camera connection and the CPU load",
                age_s,
            )
        self.passed_count += 1
        return frame
