"""Where the camera grabber gets its images: a V4L2 device, an MJPEG stream over HTTP (an IP camera, or the
UR emulator's twin camera), or a video file / image folder standing in.

Each source has ``open()`` (HardwareError when it cannot), ``grab()`` (True when a frame was captured;
blocks until the next one) and ``retrieve()`` (the BGR image of the last grab, or None). File sources
are paced at ``camera.fps`` like a camera's frame clock and can loop; ``ended`` is True once a non-looping
source ran out, so the grabber knows a reopen will not help.

A V4L2 camera also gets the profile's controls when it opens (``apply_controls``: focus, exposure, white
balance, gain), each read back: ``controls`` keeps what the camera really runs with, and one that did not
take is logged. A stream's or a file's images are what they are: their ``controls`` stay empty.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from app.config.schema import CameraConfig
from app.errors import ConfigError, HardwareError

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".tif", ".tiff")
MJPG = cv2.VideoWriter.fourcc(*"MJPG")


def fourcc_text(code: float) -> str:
    value = int(code)
    return "".join(chr((value >> (8 * i)) & 0xFF) for i in range(4)).strip("\0") or "?"


def _open_capture(
    target: int | str, failure: str, *backend_params, capture: Any = cv2.VideoCapture
) -> tuple[cv2.VideoCapture, tuple[int, int]]:
    """An opened ``capture(target, *backend_params)`` (``cv2.VideoCapture``, or a stand-in with its
    interface) and the frame size it reports; HardwareError(``failure``) when it does not open (released
    first, so no half-open device stays held)."""
    cap = capture(target, *backend_params)
    if not cap.isOpened():
        cap.release()
        raise HardwareError(failure)
    return cap, (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))


V4L2_AUTO_EXPOSURE = {True: 3.0, False: 1.0}  # V4L2 exposure_auto menu: 3 aperture priority, 1 manual
# (key, property, the auto key whose being off makes it apply): the auto switch goes first, so the
# manual value that follows is not overridden by the camera's own loop
CONTROLS = (
    ("autofocus", cv2.CAP_PROP_AUTOFOCUS, None),
    ("focus", cv2.CAP_PROP_FOCUS, "autofocus"),
    ("auto_exposure", cv2.CAP_PROP_AUTO_EXPOSURE, None),
    ("exposure", cv2.CAP_PROP_EXPOSURE, "auto_exposure"),
    ("gain", cv2.CAP_PROP_GAIN, None),
    ("auto_white_balance", cv2.CAP_PROP_AUTO_WB, None),
    ("white_balance_k", cv2.CAP_PROP_WB_TEMPERATURE, "auto_white_balance"),
)
CONTROL_KEYS = tuple(key for key, _, _ in CONTROLS)
CONTROL_TOLERANCE = 0.02  # a value read back within 2 % (or 1 unit) took: cameras round to their steps


@dataclass(frozen=True)
class ControlReading:
    """One camera control: what the profile asked for and what the camera reports afterwards."""

    key: str  # the [camera] key
    requested: float  # in the device's units (auto_exposure as the V4L2 menu value)
    read_back: float | None  # None: the backend does not report it
    accepted: bool  # set() returned True

    @property
    def took(self) -> bool:
        if not self.accepted or self.read_back is None:
            return False
        return abs(self.read_back - self.requested) <= max(1.0, CONTROL_TOLERANCE * abs(self.requested))

    def as_dict(self) -> dict[str, Any]:
        return {"requested": self.requested, "read_back": self.read_back, "took": self.took}


def control_value(cfg: CameraConfig, key: str) -> float:
    """``camera.<key>`` as the device takes it: switches as 1/0, auto exposure as the V4L2 menu value."""
    value = getattr(cfg, key)
    if key == "auto_exposure":
        return V4L2_AUTO_EXPOSURE[bool(value)]
    return float(value)


def apply_controls(cap: Any, cfg: CameraConfig) -> tuple[ControlReading, ...]:
    """Set the profile's controls on an open capture (anything with OpenCV's ``set``/``get``), read
    each back and log those that did not take. A manual value whose auto switch is on is not sent."""
    readings = []
    for key, prop, auto_key in CONTROLS:
        if auto_key is not None and getattr(cfg, auto_key):
            continue  # the camera's own loop sets it
        requested = control_value(cfg, key)
        accepted = bool(cap.set(prop, requested))
        value = float(cap.get(prop))
        reading = ControlReading(key, requested, value if value >= 0 else None, accepted)
        if not reading.took:
            log.warning("camera control %s", _refusal(reading))
        readings.append(reading)
    return tuple(readings)


def _refusal(reading: ControlReading) -> str:
    if not reading.accepted:
        return f"camera.{reading.key} = {reading.requested:g} was refused by the camera (it may lack it)"
    if reading.read_back is None:
        return f"camera.{reading.key} = {reading.requested:g} was sent but the camera does not report it"
    return (
        f"camera.{reading.key} = {reading.requested:g} did not take: the camera reports "
        f"{reading.read_back:g} (check the range with `v4l2-ctl -d DEVICE --list-ctrls`)"
    )


class Pacer:
    """Releases one frame per period on the monotonic clock; a late consumer skips, never bursts."""

    def __init__(self, fps: float, stop: threading.Event) -> None:
        self.period_s = 1.0 / fps
        self._stop = stop
        self._next_s: float | None = None

    def wait(self) -> bool:
        """Sleep until the next frame instant; False when asked to stop meanwhile."""
        now = time.monotonic()
        if self._next_s is None or now - self._next_s > self.period_s:
            self._next_s = now  # first frame, or fell behind: restart the clock instead of bursting
        delay = self._next_s - now
        if delay > 0 and self._stop.wait(delay):
            return False
        self._next_s += self.period_s
        return not self._stop.is_set()


class _CaptureSource:
    """What the live sources (V4L2 device, HTTP stream) share: one ``cv2.VideoCapture`` that ``open()`` sets,
    grabbed, retrieved and released as it is. A live source never ends: the grabber reopens it."""

    def __init__(self, cfg: CameraConfig, description: str) -> None:
        self.description = description
        self.ended = False
        self.size_px = (cfg.width_px, cfg.height_px)  # the profile's until open() reads back the real one
        self.mode = ""
        self.controls: tuple[ControlReading, ...] = ()  # as read back at the last open
        self._cap: cv2.VideoCapture | None = None

    def grab(self) -> bool:
        return self._cap is not None and self._cap.grab()

    def retrieve(self) -> np.ndarray | None:
        if self._cap is None:
            return None
        ok, image = self._cap.retrieve()
        return image if ok else None

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None


class V4L2Source(_CaptureSource):
    """A USB camera through OpenCV's V4L2 backend, mode and controls requested at open time.
    ``capture`` builds the capture (``cv2.VideoCapture``; a test's stand-in backend)."""

    def __init__(self, cfg: CameraConfig, stop: threading.Event, capture: Any = cv2.VideoCapture) -> None:
        self.cfg = cfg
        self._capture = capture
        self.device: int | str = int(cfg.device) if cfg.device.isdigit() else cfg.device
        super().__init__(cfg, f"V4L2 camera {cfg.device}")

    def open(self) -> None:
        params = [
            cv2.CAP_PROP_FOURCC, MJPG,
            cv2.CAP_PROP_FRAME_WIDTH, self.cfg.width_px,
            cv2.CAP_PROP_FRAME_HEIGHT, self.cfg.height_px,
            cv2.CAP_PROP_FPS, round(self.cfg.fps),
            cv2.CAP_PROP_BUFFERSIZE, 1,
        ]  # fmt: skip
        failure = (
            f"cannot open camera {self.cfg.device} with V4L2: check that it is plugged in "
            f"(ls /dev/v4l/by-id), that no other program uses it, and that you are in the video group"
        )
        # The driver may substitute the nearest mode it supports: read back what we really got.
        cap, (width, height) = _open_capture(
            self.device, failure, cv2.CAP_V4L2, params, capture=self._capture
        )
        self.size_px = (width, height)
        self.mode = (
            f"{width}x{height} {fourcc_text(cap.get(cv2.CAP_PROP_FOURCC))} "
            f"{cap.get(cv2.CAP_PROP_FPS):.0f} fps, {int(cap.get(cv2.CAP_PROP_BUFFERSIZE))} buffer(s)"
        )
        if (width, height) != (self.cfg.width_px, self.cfg.height_px):
            log.warning(
                "camera %s gave %dx%d instead of the requested %dx%d",
                self.cfg.device, width, height, self.cfg.width_px, self.cfg.height_px,
            )  # fmt: skip
        self.controls = apply_controls(cap, self.cfg)
        self._cap = cap


class UrlSource(_CaptureSource):
    """An MJPEG-over-HTTP stream through OpenCV's FFMPEG backend, with bounded open and read waits."""

    OPEN_TIMEOUT_MS = 3000
    READ_TIMEOUT_MS = 1000  # a stream silent this long counts as a failed grab (the grabber reopens it)

    def __init__(self, cfg: CameraConfig, stop: threading.Event) -> None:
        if not cfg.device.startswith(("http://", "https://")):
            raise ConfigError(
                f"camera.device = {cfg.device!r} is not an http URL: with camera.source = 'url' give the "
                f"stream's address, e.g. 'http://127.0.0.2:8081/wrist.mjpg'"
            )
        self.url = cfg.device
        super().__init__(cfg, f"camera stream {cfg.device}")
        self.requested_px = self.size_px

    def open(self) -> None:
        params = [
            cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, self.OPEN_TIMEOUT_MS,
            cv2.CAP_PROP_READ_TIMEOUT_MSEC, self.READ_TIMEOUT_MS,
        ]  # fmt: skip
        failure = (
            f"cannot open the camera stream {self.url} within {self.OPEN_TIMEOUT_MS / 1000:g} s: check "
            f"that the camera (or `python -m app emulate ur`, which serves the twin's) is running and "
            f"that camera.device is its URL"
        )
        cap, (width, height) = _open_capture(self.url, failure, cv2.CAP_FFMPEG, params)
        self.size_px = (width, height)
        self.mode = f"{width}x{height} {fourcc_text(cap.get(cv2.CAP_PROP_FOURCC))} over HTTP"
        if self.size_px != self.requested_px:
            log.warning("camera stream %s is %dx%d, the profile says %dx%d", self.url, width, height,
                        *self.requested_px)  # fmt: skip
        self._cap = cap


class _PacedFileSource:
    """What the file sources share: frames paced at ``camera.fps`` like a camera's frame clock, optional
    looping, and ``retrieve()`` handing back the image the last grab read. A subclass says whether it is
    open and reads the next image (setting ``_image`` and, at the end of a non-looping source, ``ended``)."""

    def __init__(self, cfg: CameraConfig, stop: threading.Event, loop: bool, kind: str) -> None:
        self.path = Path(cfg.device)
        self.loop = loop
        self.description = f"{kind} {self.path}"
        self.ended = False
        self.size_px = (cfg.width_px, cfg.height_px)
        self.mode = ""
        self.controls: tuple[ControlReading, ...] = ()  # a file's images are what they are
        self._pacer = Pacer(cfg.fps, stop)
        self._image: np.ndarray | None = None

    def grab(self) -> bool:
        # the pacer waits last: a closed or finished source fails at once instead of after a frame period
        if self.ended or not self._is_open() or not self._pacer.wait():
            return False
        return self._read_next()

    def retrieve(self) -> np.ndarray | None:
        return self._image

    def _is_open(self) -> bool:
        raise NotImplementedError

    def _read_next(self) -> bool:
        raise NotImplementedError


class VideoFileSource(_PacedFileSource):
    """A video file replayed at ``camera.fps`` (not the file's own rate), optionally looping."""

    def __init__(self, cfg: CameraConfig, stop: threading.Event, loop: bool) -> None:
        super().__init__(cfg, stop, loop, "video file")
        self._cap: cv2.VideoCapture | None = None

    def open(self) -> None:
        failure = f"cannot open the video file {self.path}: check camera.device and the codec"
        cap, self.size_px = _open_capture(str(self.path), failure)
        self.mode = f"{self.size_px[0]}x{self.size_px[1]} file at {1.0 / self._pacer.period_s:g} fps"
        self._cap, self.ended = cap, False

    def _is_open(self) -> bool:
        return self._cap is not None

    def _read_next(self) -> bool:
        cap = self._cap
        assert cap is not None  # only called while open
        ok, image = cap.read()
        if not ok and self.loop:
            cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, image = cap.read()
        if not ok:
            self.ended = not self.loop
            self._image = None
            return False
        self._image = image
        return True

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None


class ImageFolderSource(_PacedFileSource):
    """The images of a folder in name order, at ``camera.fps``; an unreadable file is a failed grab."""

    def __init__(self, cfg: CameraConfig, stop: threading.Event, loop: bool) -> None:
        super().__init__(cfg, stop, loop, "image folder")
        self._files: list[Path] = []
        self._index = 0

    def open(self) -> None:
        if not self.path.is_dir():
            raise HardwareError(f"the image folder {self.path} does not exist: check camera.device")
        files = sorted(p for p in self.path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise HardwareError(f"the image folder {self.path} holds no images ({', '.join(IMAGE_SUFFIXES)})")
        first = cv2.imread(str(files[0]), cv2.IMREAD_COLOR)
        if first is None:
            raise HardwareError(f"cannot read the image {files[0]}: check the file")
        self.size_px = (first.shape[1], first.shape[0])
        self.mode = (
            f"{self.size_px[0]}x{self.size_px[1]}, {len(files)} images at {1 / self._pacer.period_s:g} fps"
        )
        self._files, self._index, self.ended = files, 0, False

    def _is_open(self) -> bool:
        return bool(self._files)

    def _read_next(self) -> bool:
        if self._index >= len(self._files):
            if not self.loop:
                self.ended = True
                return False
            self._index = 0
        path = self._files[self._index]
        self._index += 1
        self._image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        return self._image is not None

    def close(self) -> None:
        self._files = []


def make_source(cfg: CameraConfig, stop: threading.Event, loop: bool, capture: Any = cv2.VideoCapture):
    """The frame source for ``camera.source``; the twin's camera lives in app.sim, not here. ``capture``
    builds a V4L2 camera's capture (a test's stand-in backend)."""
    if cfg.source == "usb":
        return V4L2Source(cfg, stop, capture)
    if cfg.source == "url":
        return UrlSource(cfg, stop)
    if cfg.source == "file":
        if Path(cfg.device).is_dir():
            return ImageFolderSource(cfg, stop, loop)
        return VideoFileSource(cfg, stop, loop)
    raise ConfigError(
        f"camera.source = {cfg.source!r} is not a real camera: OpenCvCamera handles 'usb' and 'file', and "
        f"'url' for a stream (the twin's camera is built by app.sim)"
    )
