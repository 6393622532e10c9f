"""Grasp success detection, pluggable: twin ground truth, the gripper's own report, an operator's word.

The grasp stage calls ``before_grasp()`` just before the fingers close, lifts, then samples
``check_now()`` while the arm holds still for ``controller.hold_s``: the grasp succeeds when every sample
passes. A verifier only *reads* (the twin's object pose, the gripper state); it never commands.

- :class:`TwinVerifier`: the object rose at least ``controller.success_lift_m`` and its centre stays
  between the fingers (near the TCP axis) for the whole hold.
- :class:`GripperVerifier` (real cell): the RG6 reports a grip, with a width near the object's when
  ``trials.object_width_mm`` is given.
- :func:`with_operator_confirm`: after the automatic verdict, ask a callback (the TUI's dialog) for the
  final word.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from app.geometry import invert, pose_to_matrix
from app.hw.contracts import Cell, Gripper

FINGER_REACH_M = 0.05  # the object centre within this of the TCP along the tool axis: between the fingers


@dataclass
class Verdict:
    success: bool
    reason: str  # empty on success
    verifier: str
    details: dict[str, Any] = field(default_factory=dict)


class GraspVerifier(Protocol):
    name: str

    def before_grasp(self) -> None: ...

    def check_now(self) -> str | None:
        """None while the grasp holds, else why it does not."""

    def details(self) -> dict[str, Any]: ...


class TwinVerifier:
    """Ground truth from the twin: ``scene.object_pose_in_base()`` and the arm's TCP pose."""

    name = "twin"

    def __init__(self, scene: Any, tcp_pose: Callable[[], np.ndarray], controller_cfg: Any) -> None:
        self.scene = scene
        self.tcp_pose = tcp_pose
        self.min_lift_m = float(controller_cfg.success_lift_m)
        self.tolerance_m = float(controller_cfg.finger_tolerance_m)
        self.rest_z_m: float | None = None
        self.last: dict[str, Any] = {}

    def before_grasp(self) -> None:
        self.rest_z_m = float(self.scene.object_pose_in_base()[2])

    def check_now(self) -> str | None:
        obj = np.asarray(self.scene.object_pose_in_base(), dtype=float)
        rest = obj[2] if self.rest_z_m is None else self.rest_z_m
        lift = float(obj[2] - rest)
        in_tool = invert(pose_to_matrix(self.tcp_pose())) @ np.append(obj[:3], 1.0)
        off_axis = float(np.hypot(in_tool[0], in_tool[1]))
        self.last = {
            "object_lift_m": lift,
            "object_off_axis_m": off_axis,
            "object_along_axis_m": float(in_tool[2]),
        }
        if lift < self.min_lift_m:
            return (
                f"the object rose {lift * 1e3:.1f} mm, less than {self.min_lift_m * 1e3:.0f} mm "
                "(controller.success_lift_m): it was not lifted"
            )
        if off_axis > self.tolerance_m or abs(in_tool[2]) > FINGER_REACH_M:
            return (
                f"the object centre is {off_axis * 1e3:.1f} mm off the tool axis and "
                f"{in_tool[2] * 1e3:.1f} mm along it: it is not between the fingers "
                f"(controller.finger_tolerance_m = {self.tolerance_m} m)"
            )
        return None

    def details(self) -> dict[str, Any]:
        return dict(self.last)


class GripperVerifier:
    """The gripper's own report: grip detected, width near the object's (when known)."""

    name = "gripper"

    def __init__(self, gripper: Gripper, expected_width_mm: float, tolerance_mm: float) -> None:
        self.gripper = gripper
        self.expected_width_mm = float(expected_width_mm)
        self.tolerance_mm = float(tolerance_mm)
        self.last: dict[str, Any] = {}

    def before_grasp(self) -> None:
        self.last = {}

    def check_now(self) -> str | None:
        state = self.gripper.read_state()
        self.last = {"grip_detected": state.grip_detected, "width_mm": state.width_mm}
        if not state.grip_detected:
            return f"the gripper reports no grip (fingers at {state.width_mm:.1f} mm): nothing is held"
        if self.expected_width_mm > 0 and abs(state.width_mm - self.expected_width_mm) > self.tolerance_mm:
            return (
                f"the grip width {state.width_mm:.1f} mm is not within {self.tolerance_mm:.1f} mm of the "
                f"object's {self.expected_width_mm:.1f} mm (trials.object_width_mm): wrong or slipped grasp"
            )
        return None

    def details(self) -> dict[str, Any]:
        return dict(self.last)


Confirm = Callable[[Verdict], bool]


def with_operator_confirm(verdict: Verdict, confirm: Confirm | None) -> Verdict:
    """The operator's final word on an automatic verdict (no callback: the verdict stands)."""
    if confirm is None:
        return verdict
    accepted = bool(confirm(verdict))
    details = {**verdict.details, "automatic_success": verdict.success, "operator_confirmed": accepted}
    if accepted:
        return Verdict(True, "", verdict.verifier + "+operator", details)
    reason = verdict.reason or "the operator judged the grasp a failure"
    return Verdict(False, reason, verdict.verifier + "+operator", details)


def build_verifier(kind: str, cell: Cell, tcp_pose: Callable[[], np.ndarray], controller_cfg: Any,
                   expected_width_mm: float = 0.0) -> GraspVerifier:  # fmt: skip
    """``auto``: the twin's ground truth where the cell has one (``cell.truth``), else the gripper's
    (``cell.gripper``)."""
    from app.errors import ConfigError

    has_truth = cell.truth is not None
    if kind == "auto":
        kind = "twin" if has_truth else "gripper"
    if kind == "twin":
        if not has_truth:
            raise ConfigError(
                "controller.verifier = 'twin' needs the twin (object ground truth); on the real cell use "
                "'gripper' or 'auto'"
            )
        return TwinVerifier(cell.truth, tcp_pose, controller_cfg)
    if kind == "gripper":
        return GripperVerifier(cell.gripper, expected_width_mm, controller_cfg.grip_width_tolerance_mm)
    raise ConfigError(f"controller.verifier = {kind!r}: choose auto, twin or gripper")
