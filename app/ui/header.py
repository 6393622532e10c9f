"""The header: which cell this is (twin or REAL, unmistakably), each device link, the robot's mode and
safety status, and the current job. Always on screen, on every pane."""

from __future__ import annotations

from typing import Any

from rich.text import Text
from textual.widgets import Static

from app.config.schema import Profile
from app.ui.cellbuild import DEVICES
from app.ui.keys import STOP_KEYS_TEXT

LINK_STYLE = {"connected": "bold green", "connecting": "yellow", "offline": "bold red", "closed": "dim"}


def kind_badge(profile: Profile, dry_run_of: str | None = None) -> Text:
    if dry_run_of is not None:
        return Text(" DRY RUN ", style="bold black on yellow")
    if profile.kind == "real":
        return Text(" REAL ROBOT ", style="bold white on red")
    return Text(" TWIN ", style="bold black on green")


def header_text(
    profile: Profile, links: dict[str, Any], snapshot: Any, job: Any, fps: float = 0.0,
    dry_run_of: str | None = None,
) -> Text:  # fmt: skip
    """Two lines: the cell (badge, profile) and the job; then each device link and the robot's state.
    ``dry_run_of``: the real profile whose twin this is (dry-run mode)."""
    text = kind_badge(profile, dry_run_of)
    if dry_run_of is not None:
        text.append("on the twin of ")
        text.append(dry_run_of, style="bold")
        text.append("  nothing connects to the robot", style="bold yellow")
    else:
        text.append(" profile ")
        text.append(profile.name, style="bold")
    if profile.kind == "real":
        text.append(f"  arm at {profile.arm.host}", style="bold red")
    text.append("   job ")
    text.append(*job_words(job))
    text.append("   STOP: ", style="bold")
    text.append(f" {STOP_KEYS_TEXT} ", style="bold white on red")
    text.append("\n")
    for name in DEVICES:
        link = links.get(name)
        state = link.state if link is not None else "connecting"
        if snapshot is not None and state == "connected" and name in snapshot.errors:
            state = "offline"
        text.append(f"{name} ")
        text.append(f"● {state}", style=LINK_STYLE.get(state, ""))
        if name == "camera" and state == "connected" and fps > 0:
            text.append(f" {fps:.0f} fps", style="dim")
        text.append("   ")
    arm = None if snapshot is None else snapshot.arm
    if arm is not None:
        text.append("mode ")
        text.append(arm.robot_mode, style="green" if arm.robot_mode == "RUNNING" else "bold yellow")
        text.append("   safety ")
        text.append(
            arm.safety_status, style="green" if arm.safety_status == "NORMAL" else "bold white on red"
        )
    else:
        text.append("mode ?   safety ?", style="dim")
    return text


def job_words(job: Any) -> tuple[str, str]:
    if job is None:
        return "idle", "dim"
    if job.running:
        return f"{job.name} running {job.elapsed_s():.0f}s", "bold cyan"
    style = {"done": "green", "stopped": "yellow", "failed": "bold red"}.get(job.status, "")
    return f"{job.name} {job.status}", style


class StatusHeader(Static):
    DEFAULT_CSS = """
    StatusHeader { height: 2; background: $panel; padding: 0 1; }
    StatusHeader.-real { background: $error 30%; }
    StatusHeader.-dry { background: $warning 30%; }
    """

    def show(
        self, profile: Profile, links: dict[str, Any], snapshot: Any, job: Any, dry_run_of: str | None = None
    ) -> None:
        fps = 0.0 if snapshot is None else snapshot.camera_fps
        self.set_class(profile.kind == "real", "-real")
        self.set_class(dry_run_of is not None, "-dry")
        text = header_text(profile, links, snapshot, job, fps, dry_run_of)
        if text != getattr(self, "_shown", None):  # an update re-lays out the screen: only on change
            self._shown = text
            self.update(text)
