"""The protective-stop dialog: why the robot stopped, [Unlock] once UR allows it, then [Resume] the job
from its last safe point (a collection: its dataset) or [Abort]. Nothing here moves the arm: resuming
starts the job again through the usual path (the stop keys work on it as on every pane)."""

from __future__ import annotations

from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widgets import Button, Label, Static

from app.ui import recovery
from app.ui.session import Session

TICK_S = 0.25


class RecoveryDialog(ModalScreen[str]):
    """Answers "resume" or "abort"."""

    DEFAULT_CSS = """
    RecoveryDialog { align: center middle; }
    RecoveryDialog > Vertical {
        width: 90; height: auto; padding: 1 2; border: thick $error; background: $surface;
    }
    RecoveryDialog #dialog-title { text-style: bold; margin-bottom: 1; }
    RecoveryDialog #recovery-status { margin-top: 1; }
    RecoveryDialog Horizontal { height: auto; margin-top: 1; }
    RecoveryDialog Button { margin-right: 2; }
    """
    AUTO_FOCUS = "#recovery-abort"  # the safe answer has the focus
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("u", "unlock", "unlock"),
        Binding("r", "resume", "resume"),
        Binding("a", "abort", "abort"),
        Binding("escape", "abort", "abort", show=False),
    ]

    def __init__(self, stop: recovery.SafetyStop, session: Session) -> None:
        super().__init__()
        self.stop, self.session = stop, session
        self.unlocked = False
        self.unlocking = False
        self.message = ""  # the last unlock attempt's answer, kept above the countdown

    def compose(self) -> ComposeResult:
        s = self.stop
        with Vertical():
            yield Label(f"{s.status.replace('_', ' ')}: {s.job} was stopped by the robot", id="dialog-title")
            yield Static(
                f"Why: {s.why}\n\nInspect the cell and remove the cause before unlocking. Then: "
                f"{s.resume_text}.",
                id="dialog-body",
            )
            yield Static("", id="recovery-status")
            with Horizontal():
                yield Button("Unlock (u)", variant="warning", id="recovery-unlock")
                yield Button("Resume (r)", variant="primary", id="recovery-resume", disabled=True)
                yield Button("Abort (a)", variant="default", id="recovery-abort")

    def on_mount(self) -> None:
        self._tick()
        self.set_interval(TICK_S, self._tick)

    def _tick(self) -> None:
        if self.unlocked or self.unlocking:
            return
        wait_s = self.stop.unlock_in_s()
        text = f"UR allows the unlock in {wait_s:.0f} s" if wait_s > 0 else "the unlock may be tried now"
        self.query_one("#recovery-status", Static).update(f"{self.message}\n{text}".strip())

    def on_button_pressed(self, event: Button.Pressed) -> None:
        {"recovery-unlock": self.action_unlock, "recovery-resume": self.action_resume}.get(
            event.button.id or "", self.action_abort
        )()

    def action_unlock(self) -> None:
        if self.unlocked or self.unlocking:
            return
        self.unlocking = True
        self.query_one("#recovery-status", Static).update("unlocking...")
        self.run_worker(self._unlock, thread=True, group="recovery", exit_on_error=False)

    def _unlock(self) -> None:
        try:
            answer = recovery.unlock(self.session, self.stop)
        except Exception as exc:  # shown in the dialog; the operator may try again
            self.app.call_from_thread(self._unlock_done, f"not unlocked: {exc}", False)
        else:
            self.app.call_from_thread(self._unlock_done, f"unlocked: {answer}", True)

    def _unlock_done(self, text: str, ok: bool) -> None:
        self.unlocking, self.unlocked, self.message = False, ok, text
        self.query_one("#recovery-status", Static).update(text)
        if ok:
            resume = self.query_one("#recovery-resume", Button)
            resume.disabled = not self.stop.resume_dir
            if self.stop.resume_dir:
                resume.focus()

    def action_resume(self) -> None:
        if self.unlocked and self.stop.resume_dir:
            self.dismiss("resume")

    def action_abort(self) -> None:
        if not self.unlocking:
            self.dismiss("abort")
