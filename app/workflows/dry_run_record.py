"""What a dry run on the twin records: every setpoint the guard sends, refuses or cannot reach, and per
control period the measured joints and any contact between the arm or the gripper and the table.

``recorded_cell(profile)`` opens the twin as ``open_cell`` does (the one guarded arm in front of the twin's
arm), but its guard is a :class:`RecordingGuard`, so the workflows run unchanged on it.
"""

from __future__ import annotations

import contextlib
import functools
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.cell_factory import OpenedCell, guard_cell
from app.config.schema import Profile
from app.control.motion import GuardedArm
from app.errors import PlanningError, SafetyError

KEEP_EVENTS = 20  # refusals and IK failures kept in full; the rest are counted
ARM_AND_FINGER_BITS = 2 | 4  # contype of arm links (2) and fingers (4) in the twin's MJCF


@dataclass
class Event:
    """A setpoint the guard refused or the arm could not reach."""

    t_s: float
    pose: list[float]
    reason: str

    def to_json(self) -> dict[str, Any]:
        return {"t_s": round(self.t_s, 4), "tcp_pose": [round(v, 4) for v in self.pose], "why": self.reason}


@dataclass
class Recording:
    setpoints: list[np.ndarray] = field(default_factory=list)  # TCP poses sent, base frame
    joints: list[np.ndarray] = field(default_factory=list)  # measured after each period
    clamped: int = 0
    refusals: list[Event] = field(default_factory=list)
    refusal_count: int = 0
    ik_failures: list[Event] = field(default_factory=list)
    ik_failure_count: int = 0
    contact_periods: int = 0  # periods with an arm or finger geom touching the table
    contact_first_s: float | None = None
    contact_geoms: set[str] = field(default_factory=set)
    deepest_contact_m: float = 0.0  # most negative MuJoCo contact distance (penetration)
    start_s: float = 0.0
    end_s: float = 0.0

    def add(self, events: list[Event], event: Event) -> None:
        if len(events) < KEEP_EVENTS:
            events.append(event)


class RecordingGuard(GuardedArm):
    """The guarded arm, recording each decision; what it refuses still raises, as on the real cell."""

    def __init__(self, arm: Any, safety: Any, stop_event: threading.Event | None, rec: Recording) -> None:
        super().__init__(arm, safety, stop_event)
        self.rec = rec

    def servo(self, tcp_pose_in_base: np.ndarray, on_violation: Any = None) -> np.ndarray:
        try:
            sent = super().servo(tcp_pose_in_base, on_violation)
        except SafetyError as exc:
            self.rec.refusal_count += 1
            self.rec.add(self.rec.refusals, self._event(tcp_pose_in_base, exc))
            raise
        except PlanningError as exc:  # the twin's IK: the pose is out of reach or needs a branch jump
            self.rec.ik_failure_count += 1
            self.rec.add(self.rec.ik_failures, self._event(tcp_pose_in_base, exc))
            raise
        if self.last_decision is not None and self.last_decision.action == "clamp":
            self.rec.clamped += 1
        self.rec.setpoints.append(np.array(sent, dtype=float))
        return sent

    def _event(self, pose: np.ndarray, exc: Exception) -> Event:
        state = self.latest_state
        t = float(state.timestamp_s) if state is not None else 0.0
        return Event(t, np.asarray(pose, dtype=float).tolist(), str(exc))


class PeriodProbe:
    """After each physics period: the arm's joints and its contacts with the table."""

    def __init__(self, physics: Any, rec: Recording) -> None:
        self.physics, self.rec = physics, rec
        model = physics.model
        self.table = int(physics.rig.table_geom)
        self.robot_geom = (np.asarray(model.geom_contype) & ARM_AND_FINGER_BITS) != 0

    def __call__(self) -> None:
        data = self.physics.data
        self.rec.joints.append(data.qpos[self.physics.idx.arm_qpos].copy())
        if data.ncon:
            self._contacts(data)

    def _contacts(self, data: Any) -> None:
        g1, g2 = np.asarray(data.contact.geom1), np.asarray(data.contact.geom2)
        other = np.where(g1 == self.table, g2, np.where(g2 == self.table, g1, -1))
        hits = np.flatnonzero((other >= 0) & self.robot_geom[np.maximum(other, 0)])
        if hits.size == 0:
            return
        rec = self.rec
        rec.contact_periods += 1
        if rec.contact_first_s is None:
            rec.contact_first_s = float(data.time)
        model = self.physics.model
        rec.contact_geoms.update(model.geom(int(g)).name or f"geom {int(g)}" for g in other[hits])
        rec.deepest_contact_m = min(rec.deepest_contact_m, float(np.min(data.contact.dist[hits])))


@contextlib.contextmanager
def recorded_cell(
    profile: Profile, image_size_px: tuple[int, int] | None = None, cancel: threading.Event | None = None
) -> Iterator[tuple[OpenedCell, Recording]]:
    """The twin of ``profile`` (kind "sim") with a recording guard, closed afterwards."""
    from app.sim import build_twin_cell

    if profile.kind != "sim":
        raise ValueError(f"recorded_cell needs a twin profile, got kind {profile.kind!r}: use twin_of()")
    twin = build_twin_cell(profile, profile.scene.seed, image_size_px=image_size_px)
    rec = Recording()
    twin.physics.add_hooks(after=PeriodProbe(twin.physics, rec))
    cell = guard_cell(twin, profile, cancel, guard_type=functools.partial(RecordingGuard, rec=rec))
    rec.start_s = float(twin.clock.now())
    try:
        yield cell, rec
    finally:
        rec.end_s = float(twin.clock.now())
        cell.close()
