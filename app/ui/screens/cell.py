"""Cell pane: the live wrist camera, TCP pose, joints and gripper; jog, gripper and free drive keys."""

from __future__ import annotations

import numpy as np
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.widgets import Static

from app.ui import workflows
from app.ui.keys import STOP_KEYS_TEXT
from app.ui.messages import JobEnded
from app.ui.screens.base import Pane, pose_lines
from app.ui.widgets.camera_view import CameraView

JOG_HELP = "\n".join(  # short lines: the side column is 60 wide at 120 columns and must not wrap
    (
        "jog   x/X ±x   y/Y ±y   z/Z ±z   t/T ±yaw",
        "step  [ smaller   ] larger",
        "grip  o open   c close      f free drive (real arm)",
        "      d doctor   D doctor + test move",
        f"STOP  {STOP_KEYS_TEXT}, on any pane, whatever has focus",
    )
)


class CellPane(Pane):
    DEFAULT_CSS = """
    CellPane #cell-camera { width: 2fr; border: round $primary; }
    CellPane #cell-side { width: 1fr; min-width: 60; }
    CellPane #cell-side Static { margin-bottom: 1; }
    """

    def compose(self) -> ComposeResult:
        with Horizontal():
            yield CameraView(id="cell-camera")
            with Vertical(id="cell-side"):
                yield Static("TCP pose: waiting for the arm", id="cell-pose")
                yield Static("", id="cell-joints")
                yield Static("", id="cell-gripper")
                yield Static("", id="cell-step")
                yield Static(JOG_HELP, id="cell-help")
                yield Static("", id="cell-last")

    def on_mount(self) -> None:
        self.query_one("#cell-camera", CameraView).border_title = "wrist camera"
        self.show_step()

    def show_step(self) -> None:
        step_m, step_rad = self.session.jog_step
        self.show_text(
            "#cell-step",
            f"step {step_m * 1e3:g} mm / {np.degrees(step_rad):g}°   "
            f"jog speed ≤ {self.session.jog_motion_cfg.max_speed_mps * 1e3:g} mm/s"
            + ("   FREE DRIVE ON" if self.session.free_drive else ""),
        )

    def poll(self) -> None:
        snap = self.session.snapshot()
        if snap is None:
            return
        self.query_one("#cell-camera", CameraView).show(snap.frame, snap.errors.get("camera", ""))
        if snap.arm is not None:
            joints = ", ".join(f"{v:+.1f}" for v in np.degrees(snap.arm.joints_rad))
            speed = float(np.linalg.norm(snap.arm.tcp_speed_in_base[:3]))
            self.show_text(
                "#cell-pose",
                f"TCP pose (base)\n{pose_lines(snap.arm.tcp_pose_in_base)}\nTCP speed {speed * 1e3:.1f} mm/s",
            )
            self.show_text("#cell-joints", f"joints (deg) [{joints}]")
        elif "arm" in snap.errors:
            self.show_text("#cell-pose", f"arm: {snap.errors['arm']}")
        g = snap.gripper
        if g is not None:
            flags = ("moving" if g.busy else "idle") + (", grip detected" if g.grip_detected else "")
            self.show_text("#cell-gripper", f"gripper width {g.width_mm:.1f} mm ({flags})")
        elif "gripper" in snap.errors:
            self.show_text("#cell-gripper", f"gripper: {snap.errors['gripper']}")
        self.show_step()

    def on_job_ended(self, message: JobEnded) -> None:
        last = self.query_one("#cell-last", Static)
        if message.error is not None:
            last.update(f"{message.name}: {message.error}")
            return
        result = message.result
        if message.name.startswith("doctor"):
            last.update(workflows.doctor_text(result))
        elif hasattr(result, "position_error_m"):
            state = "stopped" if result.cancelled else "arrived"
            last.update(f"{message.name}: {state}, {result.position_error_m * 1e3:.2f} mm from the goal")
        elif hasattr(result, "width_mm"):
            last.update(f"{message.name}: width {result.width_mm:.1f} mm")
        else:
            last.update(f"{message.name}: done")
