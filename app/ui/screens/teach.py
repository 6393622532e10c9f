"""Teach pane: pick a known object or name a new one, save P0 from the current pose, set grasp depth
and opening, and see the saved P0 and how old it is."""

from __future__ import annotations

import datetime as dt
import time

from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Horizontal
from textual.widgets import Button, Input, Label, Select, Static

from app.ui import forms, workflows
from app.ui.messages import JobEnded
from app.ui.screens.base import Pane, pose_lines
from app.ui.widgets.fields import Field

P0_REFRESH_S = 1.0


def age_text(taught_at: str, now: dt.datetime | None = None) -> str:
    """'3 min ago' for an ISO 8601 UTC stamp."""
    try:
        stamp = dt.datetime.fromisoformat(taught_at.replace("Z", "+00:00"))
    except ValueError:
        return "unknown age"
    seconds = ((now or dt.datetime.now(dt.UTC)) - stamp).total_seconds()
    for unit, size in (("day", 86400), ("h", 3600), ("min", 60)):
        if seconds >= size:
            value = seconds / size
            return f"{value:.0f} {unit}{'s' if unit == 'day' and value >= 1.5 else ''} ago"
    return f"{max(seconds, 0):.0f} s ago"


class TeachPane(Pane):
    DEFAULT_CSS = """
    TeachPane #teach-object { width: 24; }
    TeachPane #teach-p0 { margin-top: 1; }
    """

    def compose(self) -> ComposeResult:
        s = self.session
        default_object = self.operator.selected_object
        with Horizontal(classes="row"):
            yield Label("object", classes="label")
            yield Field(default_object, label="object", id="teach-object", placeholder="new object name")
            yield Select([], prompt="known objects", id="teach-pick")
            yield Label("grasp depth m", classes="label")
            yield Field(f"{s.profile.teach.grasp_depth_m:g}", label="grasp depth", kind="float",
                        id="teach-depth")  # fmt: skip
            yield Label("opening mm", classes="label")
            yield Field(f"{s.profile.gripper.open_width_mm:g}", label="opening", kind="float",
                        id="teach-open")  # fmt: skip
        with Horizontal(classes="row"):
            yield Button("Save P0 from the current pose (p)", id="teach-save", variant="primary")
            # twin only: shown once the connected cell turns out to be a twin (see poll)
            button = Button("P0 above the object (b, twin)", id="teach-from-object")
            button.display = False
            yield button
        yield Static("", id="teach-msg", classes="form-msg")
        yield Static("", id="teach-objects", classes="info")
        yield Static("", id="teach-tcp", classes="info")
        yield Static("no P0 saved for this object yet", id="teach-p0", classes="info")

    @property
    def object_name(self) -> str:
        return self.query_one("#teach-object", Input).value.strip()

    def on_mount(self) -> None:
        self._p0_shown_at = 0.0
        self._known: list[str] | None = None  # what the picker lists
        self.show_p0()

    def on_shown(self) -> None:
        self.show_p0()

    def on_input_changed(self, event: Input.Changed) -> None:
        if event.input.id == "teach-object":
            self.operator.selected_object = self.object_name
            self.show_p0()

    def on_select_changed(self, event: Select.Changed) -> None:
        if event.select.id == "teach-pick" and event.value is not Select.NULL:
            self.query_one("#teach-object", Input).value = str(event.value)  # -> on_input_changed

    def show_known(self, known: list[str]) -> None:
        """The picker lists the objects with a P0 (and the twin's); rebuilt only when that changes."""
        if known == self._known:
            return
        self._known = known
        pick = self.query_one("#teach-pick", Select)
        with self.prevent(Select.Changed):
            pick.set_options([(name, name) for name in known])
            if self.object_name in known:
                pick.value = self.object_name

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "teach-save":
            self.save(from_object=False)
        elif event.button.id == "teach-from-object":
            self.save(from_object=True)

    def save(self, from_object: bool) -> None:
        s = self.session
        g = s.profile.gripper
        try:
            if not self.object_name:
                raise forms.FieldError("object is empty: type the object's name (letters, digits, - or _)")
            depth = forms.number(self.field_value("#teach-depth"), "grasp depth", low=0.0, high=0.5, unit="m")
            opening = forms.number(self.field_value("#teach-open"), "opening", low=0.0,
                                   high=g.max_width_mm, unit="mm")  # fmt: skip
        except forms.FieldError as exc:
            self.refuse("#teach-msg", exc)
            return
        self.show_text("#teach-msg", "")
        self.operator.start_job(
            self, "teach", workflows.save_p0_here, s, self.object_name, depth, opening, from_object,
            motion=False,
        )  # fmt: skip

    def poll(self) -> None:
        button = self.query_one("#teach-from-object", Button)
        if button.display != (self.session.twin is not None):
            button.display = self.session.twin is not None
        snap = self.session.snapshot()
        if snap is not None and snap.arm is not None:
            self.show_text("#teach-tcp", f"current TCP pose (base)\n{pose_lines(snap.arm.tcp_pose_in_base)}")
        now = time.monotonic()
        if now - self._p0_shown_at > P0_REFRESH_S:  # the age ticks; the file rarely changes
            self.show_p0()

    def show_p0(self) -> None:
        self._p0_shown_at = time.monotonic()
        name = self.object_name
        try:
            known = workflows.list_objects(self.session)
            p0 = workflows.current_p0(self.session, name) if name else None
        except Exception as exc:  # a bad name or a damaged file: say so instead of crashing the pane
            self.show_text("#teach-p0", f"P0 of {name!r}: {exc}")
            return
        self.show_known(known)
        self.show_text("#teach-objects", f"objects: {', '.join(known) or 'none yet'}")
        if p0 is None:
            self.show_text("#teach-p0", f"no P0 saved for {name!r} yet")
            return
        self.show_text(
            "#teach-p0",
            f"P0 of {p0.object_name} ({p0.method}), taught {p0.taught_at} ({age_text(p0.taught_at)})\n"
            f"{pose_lines(p0.pose)}\n"
            f"grasp depth {p0.grasp_depth_m:.3f} m, opening {p0.gripper_open_mm:.0f} mm, "
            f"profile {p0.profile_name}",
        )

    def on_job_ended(self, message: JobEnded) -> None:
        """The outcome stays in the pane (a toast alone is gone in seconds)."""
        if message.error is None:
            p0, path = message.result
            self.show_text("#teach-msg", Text(f"saved: P0 of {p0.object_name} in {path}", style="green"))
            self.app.notify(f"P0 of {p0.object_name} saved to {path}")
            self.operator.selected_object = p0.object_name
        else:
            self.show_text("#teach-msg", Text(f"teach failed: {message.error}", style="bold red"))
        self.show_p0()
