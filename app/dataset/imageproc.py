"""Image preparation shared by the dataset writer and inference, so both see the same pixels."""

from __future__ import annotations

import cv2
import numpy as np

from app.errors import DatasetError

STORAGE_SIZE = (160, 120)  # (width, height) px: ~2,800 samples stay in tens of MB as PNG
PNG_COMPRESSION = 3  # zlib level: 3 is near the size of 9 at a fraction of the time


def to_storage(image_rgb: np.ndarray, size: tuple[int, int] = STORAGE_SIZE) -> np.ndarray:
    """The full camera frame resized to ``size`` = (width, height): INTER_AREA, no crop, uint8 RGB."""
    image = np.asarray(image_rgb)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise DatasetError(f"image must be (H, W, 3) uint8 RGB, got shape {image.shape} dtype {image.dtype}")
    width, height = int(size[0]), int(size[1])
    if width <= 0 or height <= 0:
        raise DatasetError(f"storage size must be positive (width, height), got {size}")
    if image.shape[1] == width and image.shape[0] == height:
        return np.ascontiguousarray(image).copy()
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)


def encode_png(image_rgb: np.ndarray, compression: int = PNG_COMPRESSION) -> bytes:
    """Lossless PNG bytes of an RGB image."""
    bgr = cv2.cvtColor(np.ascontiguousarray(image_rgb), cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, int(compression)])
    if not ok:
        raise DatasetError("OpenCV could not encode the image as PNG; check the image array")
    return buf.tobytes()


def decode_png(data: bytes) -> np.ndarray | None:
    """RGB uint8 image from PNG bytes, or None when the bytes do not decode to a 3-channel image."""
    if not data:
        return None
    bgr = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if bgr is None or bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
        return None
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG's header without decoding it; None when it is not a PNG."""
    if len(data) < 24 or not data.startswith(PNG_SIGNATURE) or data[12:16] != b"IHDR":
        return None
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
