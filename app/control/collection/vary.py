"""Pauses to vary the scene between passes of a collection run, and the prompt the operator answers.

Varying the scene (``collect.vary_every_segments = N`` > 0, for the real cell, where the scene cannot be
drawn per segment as on the twin): the run is cut into *passes* of N segments (pass k holds the segment
ids (k-1)N .. kN-1, so a resumed run keeps the same passes). Before each pass but the run's first, the
arm is brought to rest (the move finished, the stream stopped), every sample so far is written and synced,
and ``on_vary(VaryPrompt)`` blocks until the operator has changed the lighting or the clutter: True goes
on (the next move starts from the measured pose), False stops the run there, resumable as after a stop.

``VaryPauses`` is the pause half of ``collect._Run`` (a mixin): apart so that the run's loop reads on its
own; it uses the run's attributes and methods declared at its top.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from app.config.schema import Profile
from app.control.collection.capture import FrameCapture, RateMeter, SampleSink
from app.control.motion import GuardedArm
from app.errors import ConfigError

log = logging.getLogger(__name__)

AT_REST_MPS = 1e-3  # before a vary pause: the measured TCP speed is below this ...
AT_REST_RADPS = 0.01
AT_REST_TIMEOUT_S = 2.0  # ... or this much cell time has passed since the stop (then a warning)

VaryCallback = Callable[["VaryPrompt"], bool]
VARY_WHAT = "change the lighting or move the clutter; keep the object and the camera where they are"


@dataclass(frozen=True)
class VaryPrompt:
    """What ``on_vary`` is asked at a pause between two passes (the arm at rest, the samples on disk)."""

    next_pass: int  # 1-based: the pass that starts when the operator goes on
    passes: int | None  # the run's passes as estimated from the samples per segment so far
    segment_id: int  # the first segment of that pass
    samples: int  # in the dataset
    target: int
    every_segments: int

    @property
    def pass_text(self) -> str:
        """``"pass 3 of about 7"`` (or ``"pass 3"`` before any estimate)."""
        if self.passes is None:
            return f"pass {self.next_pass}"
        return f"pass {self.next_pass} of about {self.passes}"

    @property
    def text(self) -> str:
        """The request without how to answer it (each front end adds its keys)."""
        return (
            f"Vary the scene before {self.pass_text} ({self.samples}/{self.target} samples so far, "
            f"one pass every {self.every_segments} segments): {VARY_WHAT}."
        )


def check_vary(profile: Profile, on_vary: VaryCallback | None) -> None:
    """Pauses to vary the scene need someone to answer them: refused (ConfigError) without a callback."""
    every = profile.collect.vary_every_segments
    if every > 0 and on_vary is None:
        raise ConfigError(
            f"collect.vary_every_segments = {every} pauses the collection for an operator to vary the "
            "scene, but this caller has no one to ask: set it to 0 (or pass --vary-every 0 to "
            "`python -m app collect`), or run the collection from a terminal (the CLI) or the TUI"
        )


class VaryPauses:
    """The run's pauses to vary the scene (a mixin of ``collect._Run``, which sets what is declared here)."""

    cell: Any
    writer: Any
    safe_arm: GuardedArm
    capture: FrameCapture
    sink: SampleSink
    meter: RateMeter
    stop_event: threading.Event
    target: int
    segments_run: int
    vary_every: int
    on_vary: VaryCallback | None
    pauses: int
    paused_s: float
    _paused: bool

    if TYPE_CHECKING:  # the run's own (collect._Run)

        def _stop_arm(self) -> None: ...

        def report(self, force: bool) -> None: ...

    def _pass_starts(self, segment_id: int) -> bool:
        """A new pass starts at ``segment_id`` after this call ran a segment (never before the first)."""
        return self.vary_every > 0 and self.segments_run > 0 and segment_id % self.vary_every == 0

    def _vary(self, segment_id: int) -> bool:
        """Pause for the operator: the arm at rest, every sample on disk, then ask. False: stop here."""
        on_vary = self.on_vary
        if on_vary is None:  # refused up front (check_vary); without anyone to ask there is no pause
            return True
        self._stop_arm()  # the stream ends: nothing is sent while paused, the next move starts afresh
        self._wait_at_rest()
        self._flush_samples()
        prompt = self.vary_prompt(segment_id)
        log.info("pausing before %s (segment %d) to vary the scene", prompt.pass_text, segment_id)
        self._paused = True
        self.report(force=True)
        started = time.monotonic()
        try:
            go_on = bool(on_vary(prompt))
        finally:
            self._paused = False
            waited = time.monotonic() - started
            self.paused_s += waited
            self.meter.start_s += waited  # the rate and the ETA count collecting time only
            self.pauses += 1
        if self.stop_event.is_set():
            log.info("stopped during the pause before %s", prompt.pass_text)
            return False
        if not go_on:
            log.info("the operator stopped the collection before %s (resumable)", prompt.pass_text)
            self.stop_event.set()  # as a stop key: the run ends stopped, resumable
            return False
        log.info("scene varied: going on with %s", prompt.pass_text)
        self.report(force=True)
        return True

    def _wait_at_rest(self) -> None:
        """Let the arm come to rest after the stream stopped (a settled move already is, within noise)."""
        clock, period = self.cell.clock, self.safe_arm.period_s
        deadline = clock.now() + AT_REST_TIMEOUT_S
        while True:
            speed = np.asarray(self.safe_arm.peek_state().tcp_speed_in_base, dtype=float)
            moving_m, moving_rad = float(np.linalg.norm(speed[:3])), float(np.linalg.norm(speed[3:]))
            if moving_m <= AT_REST_MPS and moving_rad <= AT_REST_RADPS:
                return
            if clock.now() >= deadline or self.stop_event.is_set():
                log.warning(
                    "the arm still moves at %.1f mm/s %.3f rad/s %.1f s after the stop; pausing anyway",
                    moving_m * 1e3, moving_rad, AT_REST_TIMEOUT_S,
                )  # fmt: skip
                return
            clock.sleep(period)

    def _flush_samples(self) -> None:
        """Every sample captured so far written and synced: the dataset on disk is the run so far."""
        self.sink.close()  # drains the queue; re-raises a write error
        self.writer.sync()
        self.sink = SampleSink(self.writer)
        self.capture.sink = self.sink

    def vary_prompt(self, segment_id: int) -> VaryPrompt:
        every = self.vary_every
        samples = self.writer.count  # all written (the sink was drained)
        next_pass = segment_id // every + 1
        passes = None
        if self.capture.labelled > 0 and self.segments_run > 0:
            per_segment = self.capture.labelled / self.segments_run
            segments_left = math.ceil(max(0, self.target - samples) / per_segment)
            passes = max(next_pass, math.ceil((segment_id + segments_left) / every))
        return VaryPrompt(next_pass, passes, segment_id, samples, self.target, every)
