"""Frame capture during motion: every arm-state read feeds the ring buffer, every new frame is labelled
with the pose at its own timestamp and handed to a writer thread.

The capture hooks into the motion core as a listener of the cell's guarded arm
(``GuardedArm.listening``), which hands it every state read. ``CartesianMotion`` reads the state once per
control cycle, so the ring gets one sample per cycle and frames are labelled while the arm moves, without a
second loop and without touching the motion code. The listener only does cheap work (a deque append,
a pose interpolation); resizing, PNG encoding and disk writes run in :class:`SampleSink`'s thread so the
500 Hz loop never waits on the disk.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from app.control.collection.labels import StateRing, frame_label
from app.errors import HardwareError
from app.hw.contracts import ArmState, Camera, Frame

log = logging.getLogger(__name__)

SINK_QUEUE_FRAMES = 32  # full-size frames waiting for the disk; beyond that the capture waits


class SampleSink:
    """Appends (image, label) pairs to a DatasetWriter from its own thread, in order."""

    def __init__(self, writer: Any, max_queue: int = SINK_QUEUE_FRAMES) -> None:
        self.writer = writer
        self.written = 0
        self.error: BaseException | None = None
        self._queue: queue.Queue = queue.Queue(maxsize=max_queue)
        self._thread = threading.Thread(target=self._run, name="dataset-writer", daemon=True)
        self._thread.start()

    def put(self, image: np.ndarray, label: dict[str, Any]) -> None:
        self.raise_if_failed()
        self._queue.put((image, label))

    def raise_if_failed(self) -> None:
        if self.error is not None:
            raise self.error

    def close(self) -> None:
        """Write everything queued, stop the thread, re-raise a write error."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        self.raise_if_failed()

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self.error is not None:
                continue  # drain without writing: the collector stops at its next check
            try:
                self.writer.append(item[0], item[1])
                self.written += 1
            except BaseException as exc:  # handed to the control thread, which stops the arm
                self.error = exc


class FrameCapture:
    """The per-cycle listener: ring buffer, frame polling, labelling, quota and stop requests."""

    def __init__(
        self,
        camera: Camera,
        p0_pose_in_base: np.ndarray,
        sink: SampleSink,
        ring_capacity: int,
        frame_timeout_s: float,
        max_bracket_s: float,
        halt: threading.Event,
        stop_event: threading.Event,
        on_sample: Callable[[], None] | None = None,
        keep_fps: float = 0.0,
    ) -> None:
        self.camera = camera
        self.p0 = np.asarray(p0_pose_in_base, dtype=float)
        self.sink = sink
        self.ring = StateRing(ring_capacity)
        self.frame_timeout_s = frame_timeout_s
        self.max_bracket_s = max_bracket_s
        self.halt = halt
        self.stop_event = stop_event
        self.on_sample = on_sample
        self.labelled = 0
        self.quota = 0
        self.skipped = 0  # frames not labelled: the state samples around them were too far apart
        self.last_state: ArmState | None = None
        self._segment: int | None = None
        self._window_start_s = float("inf")
        self._last_seq: int | None = None
        self._last_frame_s = 0.0
        self._pending: deque[Frame] = deque()
        # collect.camera_fps: frames closer than this to the last kept one are dropped (a 30 fps camera
        # thinned to 10 keeps every third; the 0.9 absorbs timestamp jitter)
        self._keep_interval_s = 0.9 / keep_fps if keep_fps > 0 else 0.0
        self._last_kept_s = -np.inf

    def start_segment(self, segment_id: int) -> None:
        """Frames captured from now on (cell clock) belong to ``segment_id``."""
        self._segment = segment_id
        self._window_start_s = self.ring.newest_s if self.ring.newest_s is not None else -np.inf
        self._last_frame_s = self._window_start_s if np.isfinite(self._window_start_s) else 0.0
        self._pending.clear()

    def stop_segment(self) -> None:
        self._segment = None
        self._pending.clear()

    def __call__(self, state: ArmState) -> None:
        self.last_state = state
        self.ring.push(state)
        if self.stop_event.is_set():
            self.halt.set()
        if self._segment is None:
            return  # between segments no frame is kept: reading one would keep the twin's camera rendering
        frame = self.camera.latest()
        if frame is not None and frame.seq != self._last_seq:
            self._last_seq = frame.seq
            if frame.timestamp_s >= self._window_start_s:
                self._last_frame_s = frame.timestamp_s
                if frame.timestamp_s - self._last_kept_s >= self._keep_interval_s:
                    self._last_kept_s = frame.timestamp_s
                    self._pending.append(frame)
        self._label_pending()
        if state.timestamp_s - self._last_frame_s > self.frame_timeout_s:
            raise HardwareError(
                f"no camera frame for {state.timestamp_s - self._last_frame_s:.2f} s while collecting "
                f"(collect.frame_timeout_s = {self.frame_timeout_s} s): check the camera, then resume"
            )

    def _label_pending(self) -> None:
        segment = self._segment
        if segment is None:
            return
        while self._pending and self.labelled < self.quota:
            pose = self.ring.pose_at(self._pending[0].timestamp_s)
            if pose is None:
                return  # the frame is newer than the newest state: label it after the next read
            frame = self._pending.popleft()
            if pose.bracket_s > self.max_bracket_s:
                self.skipped += 1
                log.warning(
                    "frame %d skipped: arm states %.1f ms apart around it", frame.seq, pose.bracket_s * 1e3
                )
                continue
            self.sink.put(frame.image, frame_label(pose, self.p0, segment, frame.seq))
            self.labelled += 1
            if self.on_sample is not None:
                self.on_sample()
        if self.labelled >= self.quota:
            self.halt.set()
            self._pending.clear()


class RateMeter:
    """Samples per wall-clock second since the start, for progress and the summary."""

    def __init__(self) -> None:
        self.start_s = time.monotonic()

    def elapsed_s(self) -> float:
        return time.monotonic() - self.start_s

    def rate(self, added: int) -> float:
        elapsed = self.elapsed_s()
        return added / elapsed if elapsed > 0 else 0.0
