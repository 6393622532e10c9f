"""The live wrist-camera view: a frame drawn with half blocks, two pixels per character cell.

Each character is "▀" with the upper pixel as its foreground colour and the lower one as its background,
so a terminal cell (about twice as tall as wide) shows two square pixels. The frame is area-averaged
down to the widget's size first; the drawing is redone only when a newer frame arrives or the widget
is resized.
"""

from __future__ import annotations

import textwrap
import time

import numpy as np
from rich.color import Color
from rich.color_triplet import ColorTriplet
from rich.segment import Segment
from rich.style import Style
from rich.text import Text
from textual.strip import Strip
from textual.widget import Widget

from app.hw.contracts import Frame

UPPER_HALF = "▀"


def fit_grid(width_px: int, height_px: int, max_cols: int, max_rows: int) -> tuple[int, int]:
    """(cols, rows) of character cells that show a width x height image at its aspect ratio."""
    if max_cols < 1 or max_rows < 1 or width_px < 1 or height_px < 1:
        return 0, 0
    cols = max_cols
    rows = round(cols * height_px / width_px / 2.0)
    if rows > max_rows:
        rows = max_rows
        cols = round(rows * 2.0 * width_px / height_px)
    return max(1, min(cols, max_cols)), max(1, rows)


def downsample(image: np.ndarray, out_w: int, out_h: int) -> np.ndarray:
    """Area average of an (H, W, 3) uint8 image onto (out_h, out_w, 3); no upsampling beyond copying."""
    img = np.asarray(image, dtype=np.float64)
    h, w = img.shape[:2]
    r0, r1 = _block_edges(h, out_h)
    c0, c1 = _block_edges(w, out_w)
    # summed-area table: every output pixel is the mean of its source block
    sat = np.zeros((h + 1, w + 1, img.shape[2]), dtype=np.float64)
    sat[1:, 1:] = img.cumsum(0).cumsum(1)
    r0, r1, c0, c1 = r0[:, None], r1[:, None], c0[None, :], c1[None, :]
    total = sat[r1, c1] - sat[r0, c1] - sat[r1, c0] + sat[r0, c0]
    area = ((r1 - r0) * (c1 - c0))[..., None]
    return np.clip(np.rint(total / area), 0, 255).astype(np.uint8)


def _block_edges(size: int, out: int) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (exclusive) source index of each of ``out`` blocks over ``size`` pixels."""
    i = np.arange(out)
    start = (i * size) // out
    end = np.minimum(np.maximum(((i + 1) * size) // out, start + 1), size)
    return start, end


def halfblock_lines(image: np.ndarray, cols: int, rows: int) -> list[list[Segment]]:
    """The image as ``rows`` lines of ``cols`` half-block segments (2 pixel rows per line).

    Colours are kept to 5 bits per channel (32 levels, invisible at this size): a noisy camera then
    repeats colour pairs from frame to frame, and each distinct pair's style is built only once.
    """
    if cols < 1 or rows < 1:
        return []
    q = (downsample(image, cols, rows * 2) >> 3).astype(np.int64)
    codes = (q[..., 0] << 10) | (q[..., 1] << 5) | q[..., 2]  # (2 rows, cols) 15-bit colour codes
    pairs = ((codes[0::2] << 15) | codes[1::2]).tolist()  # upper pixel, lower pixel of each cell
    return [[Segment(UPPER_HALF, _STYLES.get(p) or _style(p)) for p in line] for line in pairs]


def halfblock_text(image: np.ndarray, cols: int, rows: int) -> Text:
    """The same drawing as a rich ``Text`` (for printing or embedding in other renderables)."""
    text = Text(no_wrap=True, overflow="crop")
    for r, line in enumerate(halfblock_lines(image, cols, rows)):
        if r:
            text.append("\n")
        for segment in line:
            text.append(segment.text, segment.style)
    return text


_STYLES: dict[int, Style] = {}
_COLOURS: list[Color | None] = [None] * (1 << 15)
_LEVEL = [round(level * 255 / 31) for level in range(32)]
_CACHE_LIMIT = 200_000  # distinct (upper, lower) pairs kept; the colour table itself is bounded


def _style(pair: int) -> Style:
    if len(_STYLES) > _CACHE_LIMIT:
        _STYLES.clear()
    style = _STYLES[pair] = Style.from_color(_colour(pair >> 15), _colour(pair & 0x7FFF))
    return style


def _colour(code: int) -> Color:
    colour = _COLOURS[code]
    if colour is None:  # level 0..31 back onto 0..255, so black and white stay exact
        rgb = (_LEVEL[code >> 10], _LEVEL[(code >> 5) & 31], _LEVEL[code & 31])
        colour = _COLOURS[code] = Color.from_triplet(ColorTriplet(*rgb))
    return colour


class CameraView(Widget):
    """Shows the newest frame given to :meth:`show`; redraws only for a newer frame or a new size."""

    # A bigger view costs the UI thread more per frame than it shows of a 160 x 120 frame.
    DEFAULT_CSS = """
    CameraView { width: 1fr; height: 1fr; min-height: 6; max-width: 82; max-height: 32; }
    """

    def __init__(
        self, *, id: str | None = None, classes: str | None = None, min_interval_s: float = 0.2
    ) -> None:
        super().__init__(id=id, classes=classes)
        self.min_interval_s = min_interval_s  # redraw at most this often: the control loop shares the CPU
        self._drawn_at = -1e9
        self._frame: Frame | None = None
        self._message = "no camera frame yet"
        self._cache: tuple[tuple[int, int, int], list[Strip]] | None = None

    @property
    def frame_seq(self) -> int | None:
        return None if self._frame is None else self._frame.seq

    def show(self, frame: Frame | None, message: str = "") -> None:
        """Hand the newest frame over (or None with the reason); cheap when nothing changed."""
        if frame is None:
            message = message or "no camera frame"
            if message != self._message or self._frame is not None:
                self._frame, self._message = None, message
                self.refresh()
            return
        now = time.monotonic()
        if self._frame is not None and now - self._drawn_at < self.min_interval_s:
            return
        if self._frame is None or frame.seq != self._frame.seq:
            self._frame, self._drawn_at = frame, now
            self.refresh()

    def render_line(self, y: int) -> Strip:
        width = self.size.width
        if self._frame is None:
            lines = textwrap.wrap(self._message, max(width, 1)) or [""]
            text = lines[y] if y < len(lines) else ""
            return Strip([Segment(text.ljust(width), Style(dim=True, italic=True))])
        strips = self._strips()
        if y >= len(strips):
            return Strip.blank(width)
        return strips[y]

    def _strips(self) -> list[Strip]:
        frame = self._frame
        if frame is None:  # render_line draws the placeholder text while there is no frame
            return []
        h, w = frame.image.shape[:2]
        cols, rows = fit_grid(w, h, self.size.width, self.size.height)
        key = (frame.seq, cols, rows)
        if self._cache is None or self._cache[0] != key:
            pad = self.size.width - cols
            strips = [
                Strip([*line, Segment(" " * pad)] if pad > 0 else line)
                for line in halfblock_lines(frame.image, cols, rows)
            ]
            self._cache = (key, strips)
        return self._cache[1]
