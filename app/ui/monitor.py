"""The cell's live state for the UI: a thread reads arm, gripper and camera a few times a second and
leaves the result in a latest-value slot.

The UI polls :meth:`CellMonitor.snapshot` on a timer; a slow terminal only skips snapshots, it never
holds up a device read, and no widget ever touches a device.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.control.motion import GuardedArm
from app.errors import AppError
from app.hw.contracts import ArmState, Cell, Frame, GripperState

log = logging.getLogger(__name__)

MONITOR_PERIOD_S = 0.05  # 20 Hz: smooth enough for the path plot, cheap for the devices
PATH_POINTS = 6000  # five minutes of TCP positions at 20 Hz
FPS_WINDOW_S = 1.0


@dataclass(frozen=True)
class CellSnapshot:
    wall_s: float
    arm: ArmState | None = None
    gripper: GripperState | None = None
    frame: Frame | None = None
    camera_fps: float = 0.0
    errors: dict[str, str] = field(default_factory=dict)  # device -> why its read failed


class CellMonitor:
    """Reads the devices of ``cell`` every ``period_s`` in its own thread."""

    def __init__(self, cell: Cell, period_s: float = MONITOR_PERIOD_S) -> None:
        self._cell = cell
        self.period_s = period_s
        self._snapshot = CellSnapshot(wall_s=time.monotonic())
        self._lock = threading.Lock()
        self._path: deque[np.ndarray] = deque(maxlen=PATH_POINTS)
        self._frames: deque[tuple[float, int]] = deque()
        self._logged: dict[str, str] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="ui-monitor", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)

    def snapshot(self) -> CellSnapshot:
        return self._snapshot

    def path_xyz(self) -> np.ndarray:
        """TCP positions (base frame, m) since :meth:`clear_path`, oldest first, shape (N, 3)."""
        with self._lock:
            return np.array(self._path) if self._path else np.zeros((0, 3))

    def clear_path(self) -> None:
        with self._lock:
            self._path.clear()

    def read_once(self) -> CellSnapshot:
        """One round of reads (the thread's body; also callable directly)."""
        errors: dict[str, str] = {}
        arm = self._read("arm", self._read_arm, errors)
        gripper = self._read("gripper", lambda: self._cell.gripper.read_state(), errors)
        frame = self._read("camera", lambda: self._cell.camera.latest(), errors)
        now = time.monotonic()
        if arm is not None:
            with self._lock:
                self._path.append(np.array(arm.tcp_pose_in_base[:3], dtype=float))
        snap = CellSnapshot(now, arm, gripper, frame, self._fps(now, frame), errors)
        self._snapshot = snap
        return snap

    def _read_arm(self) -> ArmState:
        """Past the guard when there is one: this thread's reads must not become the motion loop's
        cycle state nor reach its listeners (the state ring of a collection)."""
        arm = self._cell.arm
        return arm.peek_state() if isinstance(arm, GuardedArm) else arm.read_state()

    def _read(self, name: str, read: Any, errors: dict[str, str]) -> Any:
        try:
            value = read()
        except AppError as exc:
            errors[name] = str(exc)
            if self._logged.get(name) != str(exc):
                log.warning("%s read failed: %s", name, exc)
                self._logged[name] = str(exc)
            return None
        self._logged.pop(name, None)
        return value

    def _fps(self, now: float, frame: Frame | None) -> float:
        if frame is not None and (not self._frames or self._frames[-1][1] != frame.seq):
            self._frames.append((now, frame.seq))
        while self._frames and now - self._frames[0][0] > FPS_WINDOW_S:
            self._frames.popleft()
        if len(self._frames) < 2:
            return 0.0
        (t0, s0), (t1, s1) = self._frames[0], self._frames[-1]
        return (s1 - s0) / (t1 - t0) if t1 > t0 else 0.0

    def _run(self) -> None:
        next_s = time.monotonic()
        while not self._stop.is_set():
            try:
                self.read_once()
            except Exception:  # the monitor must outlive a bad read; the error is in the log
                log.exception("cell monitor read failed")
            next_s += self.period_s
            delay = next_s - time.monotonic()
            if delay < 0:
                next_s = time.monotonic()
                delay = 0.0
            self._stop.wait(delay)
