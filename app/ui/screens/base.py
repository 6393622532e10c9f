"""What every pane shares: access to the session and a poll hook the app calls while it is shown."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, cast

import numpy as np
from rich.text import Text
from textual.containers import Vertical
from textual.widgets import Input, Static

from app.ui.messages import JobEnded

if TYPE_CHECKING:  # the app imports the panes: only the type checker follows this way back
    from app.ui.app import OperatorApp
    from app.ui.session import Session


class Pane(Vertical):
    """A workflow pane. ``poll`` runs on the app's timer while the pane is visible."""

    DEFAULT_CSS = """
    Pane { padding: 0 1; }
    Pane .row { height: auto; }
    Pane .label { width: auto; padding: 1 1 0 0; }
    Pane .info { height: auto; }
    Pane Input { width: 16; }
    Pane Select { width: 24; }
    Pane .form-msg { height: auto; color: $warning; }
    """

    @property
    def operator(self) -> OperatorApp:
        """The operator app this pane lives in (its jobs, its selected object)."""
        return cast("OperatorApp", self.app)

    @property
    def session(self) -> Session:
        return self.operator.session

    def show_text(self, selector: str, content: Any) -> None:
        """Update a Static/Label only when its content changed (an update re-lays out the screen).

        Plain strings are shown as they are, never parsed as markup: a ``[stopped]`` or a path with
        brackets must reach the operator intact."""
        if isinstance(content, str):
            content = Text(content)
        shown = self.__dict__.setdefault("_shown_text", {})
        if shown.get(selector) != content:
            shown[selector] = content
            self.query_one(selector, Static).update(content)

    def field_value(self, selector: str) -> str:
        return self.query_one(selector, Input).value

    def refuse(self, selector: str, error: Exception) -> None:
        """A form the pane will not run: the reason stays beside the form and is announced once."""
        self.show_text(selector, Text(str(error)))
        self.app.notify(str(error), title="not started", severity="warning", timeout=6)

    def poll(self) -> None:
        """Refresh from the session's latest values (called a few times a second)."""

    def on_shown(self) -> None:
        """The operator switched to this pane: reread what may have changed on disk meanwhile."""

    def on_job_ended(self, message: JobEnded) -> None:
        """A job this pane started has ended."""


def pose_lines(pose: np.ndarray) -> str:
    """A TCP pose for the operator: position in mm, rotation vector in rad and the yaw in degrees."""
    from app.geometry import rotvec_to_matrix, yaw_of

    p = np.asarray(pose, dtype=float)
    yaw = np.degrees(yaw_of(rotvec_to_matrix(p[3:])))
    return (
        f"x {p[0] * 1e3:+9.2f} mm   y {p[1] * 1e3:+9.2f} mm   z {p[2] * 1e3:+9.2f} mm\n"
        f"rx {p[3]:+7.4f}  ry {p[4]:+7.4f}  rz {p[5]:+7.4f} rad   yaw {yaw:+7.2f}°"
    )
