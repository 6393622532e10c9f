"""Failure contact sheets: the frames a failed trial's controller acted on, each with the correction the
model predicted from it and (on the twin) the true one, so one can see why the trial failed.

The runner writes one PNG per failed trial beside the trial log (:func:`sheet_file_name`:
``<log stem>-<trial_id>.failure.png``, atomically) and names it in the trial record. Everything here is a
pure function of arrays and strings; only :func:`write_sheet` touches the disk.

Conventions (what a tile shows):

- Arrows start at the image centre and show the correction's (x, y) in the tool frame at the frame's
  instant, ``px_per_mm`` tile pixels per millimetre (the tile's scale bar names it): **tool +x points
  right in the image, tool +y points down** (:func:`image_offset_px`). That is how the wrist camera is
  mounted (``app.sim.mjcf_arm.camera_body``: image x is flange x, the image's up is about flange -y, the
  camera looking along the tool z axis, tilted toward it; the tool frame is the flange frame moved by
  ``arm.tcp_offset_m``, no rotation). So an arrow points the way the tool has to move as seen in the
  picture, toward where P0 lies in it. It is a direction, not a projection of P0: the camera sits beside
  the tool axis, so the image centre is not where the TCP is.
- Green: the predicted correction. Magenta: the true one, ``relative_pose(TCP at the frame's instant,
  true P0)`` in the tool frame, the dataset labels' convention
  (``app.control.collection.labels.correction_to_p0``); on the real cell there is no truth and a tile
  shows only the prediction. A red border: the frame whose prediction (or its servo target) was refused
  and stopped the stage.
- Text under the image: the stage and the camera's frame number, then predicted and true
  ``dx dy dz`` (mm, tool frame) and ``dyaw`` (deg, about the tool z axis).
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from app.dataset import encode_png
from app.dataset.format import write_file_atomic
from app.geometry import matrix_to_quat, quat_to_matrix, relative_pose, yaw_of

SHEET_FRAMES = 12  # acted-on frames kept per attempt (spread over it, the last always among them)
SHEET_COLUMNS = 4
TILE_WIDTH_PX = 320  # a 160 x 120 storage image drawn at twice its size
TEXT_LINE_PX = 15
TILE_TEXT_LINES = 3
TITLE_LINE_PX = 18
GAP_PX = 4
ARROW_ROOM = 0.85  # the longest arrow of a tile reaches this fraction of the way to the nearer edge

PREDICTED_RGB = (40, 230, 40)
TRUE_RGB = (255, 0, 255)
REFUSED_RGB = (255, 40, 40)
TEXT_RGB = (235, 235, 235)
MUTED_RGB = (150, 150, 150)
BACKGROUND_RGB = (28, 28, 28)
OUTLINE_RGB = (0, 0, 0)
FONT = cv2.FONT_HERSHEY_SIMPLEX
TILE_FONT_SCALE = 0.38
TITLE_FONT_SCALE = 0.45


class SheetFrame(Protocol):
    """What a tile needs of an acted-on frame (``app.control.grasping`` keeps them as ``ActedFrame``)."""

    @property
    def stage(self) -> str: ...

    @property
    def frame_seq(self) -> int: ...

    @property
    def image(self) -> np.ndarray: ...

    @property
    def t_xyz_m(self) -> np.ndarray: ...

    @property
    def q_wxyz(self) -> np.ndarray: ...

    @property
    def tcp_pose_in_base(self) -> np.ndarray | None: ...

    @property
    def refused(self) -> str: ...


def true_correction(
    tcp_pose_in_base: np.ndarray, p0_pose_in_base: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(t_xyz_m, q_wxyz, w >= 0): the true P0 seen from the TCP, in the tool frame, as the labels have it."""
    t = relative_pose(np.asarray(tcp_pose_in_base, dtype=float), np.asarray(p0_pose_in_base, dtype=float))
    return t[:3, 3].copy(), matrix_to_quat(t[:3, :3])


def yaw_deg(q_wxyz: np.ndarray) -> float:
    """The correction's rotation about the tool z axis (deg); NaN for a quaternion that is not finite."""
    q = np.asarray(q_wxyz, dtype=float)
    if not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-12:
        return math.nan
    return math.degrees(yaw_of(quat_to_matrix(q)))


def image_offset_px(t_xyz_m: np.ndarray, px_per_mm: float) -> tuple[float, float]:
    """(du, dv) in image pixels (u right, v down) of a tool-frame correction's (x, y): +x right, +y down."""
    t = np.asarray(t_xyz_m, dtype=float)
    return float(t[0] * 1e3 * px_per_mm), float(t[1] * 1e3 * px_per_mm)


def _nice_below(value: float) -> float:
    """The largest 1-2-5 step number not above ``value`` (> 0)."""
    exp = math.floor(math.log10(value))
    for mantissa in (5.0, 2.0, 1.0):
        if mantissa * 10.0**exp <= value:
            return mantissa * 10.0**exp
    return 10.0 ** (exp - 1) * 5.0


def auto_px_per_mm(extent_mm: float, room_px: float) -> float:
    """A 1-2-5 scale at which an arrow of ``extent_mm`` (at least 0.5 mm) fits in ``room_px``."""
    return _nice_below(room_px / max(extent_mm, 0.5))


def _planar_mm(t: np.ndarray | None) -> float:
    if t is None or not np.all(np.isfinite(t[:2])):
        return 0.0
    return float(np.hypot(t[0], t[1]) * 1e3)


def _fmt(t: np.ndarray | None, q: np.ndarray | None) -> str:
    if t is None or q is None:
        return "unknown (no ground truth)"
    xyz = " ".join(f"{v * 1e3:+6.1f}" if math.isfinite(v) else "   nan" for v in np.asarray(t, dtype=float))
    yaw = yaw_deg(q)
    return f"{xyz} mm {yaw:+5.1f} deg" if math.isfinite(yaw) else f"{xyz} mm   nan deg"


def _text(
    img: np.ndarray,
    text: str,
    org: tuple[int, int],
    rgb: tuple[int, int, int],
    scale: float,
    boxed: bool = False,
) -> None:
    """Text at ``org`` (its baseline's left end); ``boxed``: on a dark box (over an image)."""
    if boxed:
        (w, h), base = cv2.getTextSize(text, FONT, scale, 1)
        cv2.rectangle(img, (org[0] - 2, org[1] - h - 2), (org[0] + w + 2, org[1] + base), BACKGROUND_RGB, -1)
    cv2.putText(img, text, org, FONT, scale, rgb, 1, cv2.LINE_AA)


def _arrow(
    img: np.ndarray, centre: tuple[int, int], t: np.ndarray, px_per_mm: float, rgb, width: int
) -> None:
    if not np.all(np.isfinite(np.asarray(t, dtype=float)[:2])):
        return
    du, dv = image_offset_px(t, px_per_mm)
    tip = (round(centre[0] + du), round(centre[1] + dv))
    length = math.hypot(du, dv)
    if length < 3.0:  # no visible arrow: a dot says "no planar correction"
        cv2.circle(img, centre, width + 1, rgb, -1, cv2.LINE_8)
        return
    tip_length = min(0.35, 9.0 / length)
    cv2.arrowedLine(img, centre, tip, OUTLINE_RGB, width + 2, cv2.LINE_8, tipLength=tip_length)
    cv2.arrowedLine(img, centre, tip, rgb, width, cv2.LINE_8, tipLength=tip_length)


def _scale_bar(img: np.ndarray, px_per_mm: float) -> None:
    """A bar of a 1-2-5 number of millimetres, 20..80 px long, at the image's lower left."""
    bar_mm = _nice_below(60.0 / px_per_mm)
    bar_px = round(bar_mm * px_per_mm)
    h = img.shape[0]
    x0, y = 8, h - 8
    cv2.line(img, (x0, y), (x0 + bar_px, y), OUTLINE_RGB, 4, cv2.LINE_8)
    cv2.line(img, (x0, y), (x0 + bar_px, y), TEXT_RGB, 2, cv2.LINE_8)
    _text(img, f"{bar_mm:g} mm", (x0, y - 7), TEXT_RGB, TILE_FONT_SCALE, boxed=True)


def draw_tile(
    image_rgb: np.ndarray, predicted_t: np.ndarray, predicted_q: np.ndarray,
    true_t: np.ndarray | None = None, true_q: np.ndarray | None = None, *,
    label: str = "", refused: str = "", px_per_mm: float | None = None, width_px: int = TILE_WIDTH_PX,
) -> np.ndarray:  # fmt: skip
    """One tile (RGB uint8): the image scaled to ``width_px`` wide with the arrows (module docstring),
    a centre mark and a scale bar, then ``TILE_TEXT_LINES`` lines of text below it.

    ``px_per_mm`` None: the 1-2-5 scale at which the longer arrow fits the tile."""
    image = np.asarray(image_rgb, dtype=np.uint8)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"a tile's image is (H, W, 3) RGB, got shape {image.shape}")
    h, w = image.shape[:2]
    height_px = max(1, round(h * width_px / w))
    shown = cv2.resize(image, (width_px, height_px), interpolation=cv2.INTER_NEAREST)
    centre = (width_px // 2, height_px // 2)
    if px_per_mm is None:
        room = ARROW_ROOM * min(width_px, height_px) / 2
        px_per_mm = auto_px_per_mm(max(_planar_mm(predicted_t), _planar_mm(true_t)), room)
    cv2.drawMarker(shown, centre, OUTLINE_RGB, cv2.MARKER_CROSS, 13, 3)
    cv2.drawMarker(shown, centre, TEXT_RGB, cv2.MARKER_CROSS, 11, 1)
    if true_t is not None:
        _arrow(shown, centre, true_t, px_per_mm, TRUE_RGB, 3)
    _arrow(shown, centre, predicted_t, px_per_mm, PREDICTED_RGB, 2)
    _scale_bar(shown, px_per_mm)
    if refused:
        cv2.rectangle(shown, (1, 1), (width_px - 2, height_px - 2), REFUSED_RGB, 3)
    band = np.full((TILE_TEXT_LINES * TEXT_LINE_PX + 4, width_px, 3), BACKGROUND_RGB, dtype=np.uint8)
    baseline = lambda i: (i + 1) * TEXT_LINE_PX - 3  # noqa: E731
    _text(band, label, (4, baseline(0)), TEXT_RGB, TILE_FONT_SCALE)
    if refused:
        size = cv2.getTextSize(label, FONT, TILE_FONT_SCALE, 1)[0][0]
        _text(band, f"refused: {refused}", (12 + size, baseline(0)), REFUSED_RGB, TILE_FONT_SCALE)
    _text(band, "pred " + _fmt(predicted_t, predicted_q), (4, baseline(1)), PREDICTED_RGB, TILE_FONT_SCALE)
    true_rgb = TRUE_RGB if true_t is not None else MUTED_RGB
    _text(band, "true " + _fmt(true_t, true_q), (4, baseline(2)), true_rgb, TILE_FONT_SCALE)
    return np.vstack([shown, band])


def sheet_grid(n_tiles: int, columns: int = SHEET_COLUMNS) -> tuple[int, int]:
    """(rows, columns) of a sheet of ``n_tiles`` tiles."""
    if n_tiles < 1:
        raise ValueError("a contact sheet needs at least one tile")
    cols = min(columns, n_tiles)
    return math.ceil(n_tiles / cols), cols


def _wrap(lines: Sequence[str], width_px: int) -> list[str]:
    char_px = cv2.getTextSize("M" * 20, FONT, TITLE_FONT_SCALE, 1)[0][0] / 20
    chars = max(20, int((width_px - 12) / char_px))
    return [part for line in lines for part in (textwrap.wrap(line, chars) or [""])]


def compose_sheet(
    tiles: Sequence[np.ndarray], title_lines: Sequence[str], columns: int = SHEET_COLUMNS
) -> np.ndarray:
    """The tiles (all one size) in a grid of :func:`sheet_grid`, row by row, under the title (RGB)."""
    rows, cols = sheet_grid(len(tiles), columns)
    th, tw = tiles[0].shape[:2]
    if any(t.shape != tiles[0].shape for t in tiles):
        raise ValueError("the tiles of a contact sheet must all have one size")
    width = cols * tw + (cols + 1) * GAP_PX
    title = _wrap(title_lines, width)
    top = len(title) * TITLE_LINE_PX + 2 * GAP_PX
    sheet = np.full((top + rows * th + (rows + 1) * GAP_PX, width, 3), BACKGROUND_RGB, dtype=np.uint8)
    for i, line in enumerate(title):
        _text(sheet, line, (GAP_PX + 2, GAP_PX + (i + 1) * TITLE_LINE_PX - 4), TEXT_RGB, TITLE_FONT_SCALE)
    for i, tile in enumerate(tiles):
        r, c = divmod(i, cols)
        y, x = top + GAP_PX + r * (th + GAP_PX), GAP_PX + c * (tw + GAP_PX)
        sheet[y : y + th, x : x + tw] = tile
    return sheet


LEGEND = (
    "arrows from the image centre: the correction's (x, y) in the tool frame, +x right, +y down; "
    "green predicted, magenta true, each tile's bar its scale; text: dx dy dz (mm), dyaw (deg); red border: "
    "the refused frame"
)


def render_failure_sheet(
    frames: Sequence[SheetFrame], true_p0_pose_in_base: Sequence[float] | np.ndarray | None,
    title_lines: Sequence[str], *, px_per_mm: float | None = None,
) -> np.ndarray:  # fmt: skip
    """The contact sheet of a trial's acted-on frames (RGB): one tile per frame, in order.

    ``true_p0_pose_in_base`` None (the real cell): the tiles show the prediction only."""
    if not frames:
        raise ValueError("no acted-on frames to draw")
    p0 = None if true_p0_pose_in_base is None else np.asarray(true_p0_pose_in_base, dtype=float)
    size = np.asarray(frames[0].image).shape[1::-1]  # (width, height): a camera's frames share one size
    tiles: list[np.ndarray] = []
    for f in frames:
        true_t = true_q = None
        if p0 is not None and f.tcp_pose_in_base is not None:
            true_t, true_q = true_correction(f.tcp_pose_in_base, p0)
        image = np.asarray(f.image, dtype=np.uint8)
        if image.shape[1::-1] != size:  # a mixed list: every tile as large as the first
            image = np.asarray(cv2.resize(image, size, interpolation=cv2.INTER_AREA), dtype=np.uint8)
        label = f"{f.stage}  frame {f.frame_seq}"
        tile = draw_tile(
            image, f.t_xyz_m, f.q_wxyz, true_t, true_q, label=label, refused=f.refused, px_per_mm=px_per_mm
        )
        tiles.append(tile)
    return compose_sheet(tiles, [*title_lines, LEGEND])


def sheet_file_name(log_path: Path | str, trial_id: str) -> str:
    """``<log stem>-<trial_id>.failure.png``: the sheet's name beside the trial log."""
    return f"{Path(log_path).name.removesuffix('.jsonl')}-{trial_id}.failure.png"


def write_sheet(path: Path, image_rgb: np.ndarray) -> None:
    """The sheet as a PNG, atomically (a temporary file, then ``os.replace``): never half a PNG."""
    write_file_atomic(Path(path), encode_png(image_rgb))
