"""The operator's terminal UI (Textual): a status header, one pane per workflow, a footer of keys.

Keyboard first: F1-F6 switch panes from anywhere (1-6 too, while no text field has the cursor), each
pane's keys show in the footer while they act, the command palette (ctrl+p) lists every action, and
the stop keys (space, ctrl+c) stop all motion on every pane and in every dialog, whatever has focus:
:meth:`OperatorApp.on_event` takes them before any widget sees the key. Every long action runs as a
Textual thread worker around a :class:`~app.ui.session.Session` method; a timer polls the session's
latest values a few times a second.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable, Iterable
from functools import partial
from typing import Any, ClassVar

from textual import events
from textual.app import App, ComposeResult, SystemCommand
from textual.binding import Binding, BindingType
from textual.css.query import NoMatches
from textual.screen import Screen
from textual.widgets import Footer, TabbedContent, TabPane
from textual.worker import Worker, WorkerState

from app.ui import dry_run, recovery
from app.ui.commands import PANE_OF_ACTION, palette_entries
from app.ui.header import StatusHeader
from app.ui.keys import PANE_FUNCTION_KEYS, STOP_KEYS, STOP_KEYS_TEXT, is_stop_key
from app.ui.messages import BufferLogHandler, JobEnded
from app.ui.screens.base import Pane
from app.ui.screens.cell import CellPane
from app.ui.screens.collect import CollectPane
from app.ui.screens.confirm import ConfirmMotion
from app.ui.screens.logs import LogsPane
from app.ui.screens.recovery import RecoveryDialog
from app.ui.screens.teach import TeachPane
from app.ui.screens.train import TrainPane
from app.ui.screens.trials import TrialsPane
from app.ui.session import Session
from app.ui.workflows import doctor_job

log = logging.getLogger(__name__)

POLL_HZ = 8.0
SWITCH_INTERVAL_S = 0.001
PANES: tuple[tuple[str, str, type[Pane]], ...] = (
    ("cell", "1 Cell", CellPane),
    ("teach", "2 Teach", TeachPane),
    ("collect", "3 Collect", CollectPane),
    ("train", "4 Train", TrainPane),
    ("trials", "5 Trials", TrialsPane),
    ("logs", "6 Logs", LogsPane),
)
_JOG = Binding.Group("jog", compact=True)
_STEP = Binding.Group("step", compact=True)


class OperatorApp(App[int]):
    TITLE = "c2f grasp operator"
    CSS = """
    Screen { layout: vertical; }
    TabbedContent { height: 1fr; }
    TabPane { padding: 0; }
    """
    BINDINGS: ClassVar[list[BindingType]] = [
        # on_event takes the stop keys first; the bindings put them in the footer and the key map
        Binding(STOP_KEYS[0], "stop", "STOP", priority=True, key_display="space"),
        Binding(STOP_KEYS[1], "stop", "STOP", priority=True, show=False),
        Binding("ctrl+q", "quit", "quit"),
        *(
            Binding(str(i + 1), f"show('{pid}')", title, show=False)
            for i, (pid, title, _) in enumerate(PANES)
        ),
        *(
            # one footer entry stands for all six: "F1-F6 panes"
            Binding(
                key,
                f"show('{pid}')",
                "panes" if i == 0 else title,
                show=i == 0,
                key_display="F1-F6" if i == 0 else None,
            )
            for i, (key, (pid, title, _)) in enumerate(zip(PANE_FUNCTION_KEYS, PANES, strict=True))
        ),
        Binding("x", "jog('x', 1)", "±x", group=_JOG),
        Binding("X", "jog('x', -1)", "±x", group=_JOG),
        Binding("y", "jog('y', 1)", "±y", group=_JOG),
        Binding("Y", "jog('y', -1)", "±y", group=_JOG),
        Binding("z", "jog('z', 1)", "±z", group=_JOG),
        Binding("Z", "jog('z', -1)", "±z", group=_JOG),
        Binding("t", "jog('yaw', 1)", "±yaw", group=_JOG),
        Binding("T", "jog('yaw', -1)", "±yaw", group=_JOG),
        Binding("left_square_bracket", "step(-1)", "step", group=_STEP, key_display="["),
        Binding("right_square_bracket", "step(1)", "step", group=_STEP, key_display="]"),
        Binding("o", "gripper(True)", "open"),
        Binding("c", "gripper(False)", "close"),
        Binding("f", "free_drive", "free drive"),
        Binding("d", "doctor(False)", "doctor"),
        Binding("D", "doctor(True)", "doctor+move", show=False),
        Binding("p", "save_p0", "save P0"),
        Binding("b", "p0_from_object", "P0 above object"),
        Binding("n", "collect_start", "start"),
        Binding("r", "collect_resume", "resume"),
        Binding("k", "collect_check", "check"),
        Binding("n", "train_start", "train"),
        Binding("n", "trial_one", "one trial"),
        Binding("m", "trial_batch", "batch"),
        Binding("l", "trial_log", "open log"),
        Binding(dry_run.KEY, "dry_run", "dry run (twin)"),
    ]

    def __init__(self, session: Session, log_handler: BufferLogHandler | None = None) -> None:
        super().__init__()
        self.session = session
        self.log_handler = log_handler or BufferLogHandler()
        profile = session.profile
        self.selected_object = profile.scene.object if profile.kind == "sim" else "object"
        self._owners: dict[Worker, Pane] = {}
        self._quitting = False
        self.sub_title = dry_run.mode_title(session)

    # --- layout and timers --------------------------------------------------------------------------

    def compose(self) -> ComposeResult:
        yield StatusHeader(id="status")
        with TabbedContent(id="tabs", initial="cell"):
            for pane_id, title, pane in PANES:
                with TabPane(title, id=pane_id):
                    yield pane(id=f"pane-{pane_id}")
        yield Footer()

    def on_mount(self) -> None:
        # The twin's physics, the control loop and the UI share one interpreter: hand the GIL over more
        # often than the default 5 ms, so a 2 ms control thread is not kept waiting behind a redraw.
        self._switch_interval_s = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        logging.getLogger().addHandler(self.log_handler)
        self.set_interval(1.0 / POLL_HZ, self._poll)
        self.run_worker(
            self.session.connect, name="connect", group="connect", thread=True, exit_on_error=False
        )
        self._poll()

    async def on_event(self, event: events.Event) -> None:
        """The stop keys act here, before any widget, dialog or binding can take them (a text field
        would otherwise type the space); every other event goes on as Textual routes it."""
        if isinstance(event, events.Key) and not event.is_forwarded and is_stop_key(event.key):
            event.prevent_default()
            event.stop()
            self.action_stop()
            return
        await super().on_event(event)

    def on_unmount(self) -> None:
        logging.getLogger().removeHandler(self.log_handler)
        sys.setswitchinterval(self._switch_interval_s)

    def pane(self, pane_id: str) -> Pane:
        return self.query_one(f"#pane-{pane_id}", Pane)

    @property
    def active_pane_id(self) -> str:
        return str(self.query_one("#tabs", TabbedContent).active)

    def _poll(self) -> None:
        if self._quitting and not self.is_running:
            return
        try:
            self._refresh_from_session()
        except NoMatches:  # the screen is being torn down (quit): nothing left to draw on
            return

    def _refresh_from_session(self) -> None:
        s = self.session
        dry_run_of = s.real_profile.name if s.dry_run else None
        self.query_one("#status", StatusHeader).show(
            s.profile, s.links(), s.snapshot(), s.jobs.last(), dry_run_of
        )
        self.sub_title = dry_run.mode_title(s)  # a reactive: redrawn only when the mode changed
        self.query_one("#pane-logs", LogsPane).add_lines(self.log_handler.drain())
        if s.connected:
            self.pane(self.active_pane_id).poll()

    def on_tabbed_content_tab_activated(self, event: TabbedContent.TabActivated) -> None:
        self.refresh_bindings()
        if self.session.connected and event.pane is not None and event.pane.id:
            self.pane(event.pane.id).on_shown()

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        pane_id = PANE_OF_ACTION.get(action)
        if pane_id is None:
            return True
        if action == "p0_from_object" and self.session.profile.kind != "sim":
            return False
        return self.active_pane_id == pane_id

    def get_system_commands(self, screen: Screen) -> Iterable[SystemCommand]:
        yield from super().get_system_commands(screen)
        for title, help_text, action in palette_entries(self.session.profile.kind):
            yield SystemCommand(title, help_text, partial(self.run_palette_action, action))

    async def run_palette_action(self, action: str) -> None:
        """A palette entry: show the pane that owns the action first (its keys are gated by pane)."""
        pane_id = PANE_OF_ACTION.get(action.split("(")[0])
        if pane_id is not None:
            self.action_show(pane_id)
        await self.run_action(action)

    # --- jobs ---------------------------------------------------------------------------------------

    def start_job(
        self, owner: Pane, name: str, fn: Callable[..., Any], *args: Any, motion: bool, describe: str = "",
        **kwargs: Any,
    ) -> None:  # fmt: skip
        """Run ``fn(*args, **kwargs)`` in a thread worker; on a REAL profile the first motion asks first."""
        s = self.session
        if self._quitting:
            return
        if not s.connected:
            self.notify("the cell is not connected yet", severity="warning", timeout=3)
            return
        busy = s.jobs.current()
        if busy is not None:
            self.notify(
                f"{busy.name} is running: wait, or stop it ({STOP_KEYS_TEXT})", severity="warning", timeout=2
            )
            return
        job = partial(fn, *args, **kwargs)
        if motion and s.needs_confirmation():

            def answered(ok: bool | None) -> None:
                if ok:
                    s.confirm_motion()
                    self._launch(owner, name, job)
                else:
                    self.notify("cancelled: nothing was sent to the robot", timeout=3)

            self.push_screen(ConfirmMotion(s.profile.name, s.profile.arm.host, describe or name), answered)
            return
        self._launch(owner, name, job)

    def _launch(self, owner: Pane, name: str, job: Callable[[], Any]) -> None:
        self.session.release_stop()
        worker = self.run_worker(job, name=name, group="jobs", thread=True, exit_on_error=False)
        self._owners[worker] = owner

    def on_worker_state_changed(self, event: Worker.StateChanged) -> None:
        worker, state = event.worker, event.state
        if state not in (WorkerState.SUCCESS, WorkerState.ERROR, WorkerState.CANCELLED):
            return
        error = worker.error if state == WorkerState.ERROR else None
        if worker.group == "connect":
            if error is not None:
                self.notify(f"could not connect the cell: {error}", severity="error", timeout=10)
        elif worker.group == "shutdown":
            self.exit(0)
        elif worker in self._owners:
            owner = self._owners.pop(worker)
            if error is not None:
                log.error("%s failed: %s", worker.name, error)
                self.notify(str(error), title=f"{worker.name} failed", severity="error", timeout=8)
            result = worker.result if state == WorkerState.SUCCESS else None
            if not dry_run.show_ended(owner, result):
                owner.post_message(JobEnded(worker.name, result, error))
            if error is not None:
                self._offer_recovery(owner, error)

    def _offer_recovery(self, owner: Pane, error: BaseException) -> None:
        """A job the robot's protective stop ended: the recovery dialog (why, unlock, resume or abort)."""
        stop = recovery.safety_stop_of(self.session, self.session.jobs.last(), error)
        if stop is None:
            return

        def answered(answer: str | None) -> None:
            resume = getattr(owner, "resume_run", None)
            if answer == "resume" and stop.resume_dir and resume is not None:
                resume(stop.resume_dir)
            else:
                self.notify(f"{stop.job} aborted after the stop", timeout=4)

        self.push_screen(RecoveryDialog(stop, self.session), answered)

    # --- actions ------------------------------------------------------------------------------------

    def action_stop(self) -> None:
        self.session.halt("stop key")
        self.notify("STOP: motion halted", severity="warning", timeout=3)

    def action_show(self, pane_id: str) -> None:
        """Switch panes from any focus: the focus is let go first, or the tabs would follow it back to
        the old pane (a focused widget pulls its pane to the front), and no field keeps the cursor."""
        self.main_screen.set_focus(None)
        self.query_one("#tabs", TabbedContent).active = pane_id

    @property
    def main_screen(self) -> Screen:
        """The screen of the panes (below any dialog or the palette)."""
        return self.screen_stack[0]

    def action_jog(self, axis: str, direction: int) -> None:
        step_m, _ = self.session.jog_step
        name = f"jog {axis}{'+' if direction > 0 else '-'}"
        pane = self.pane("cell")
        what = f"{name} (step {step_m * 1e3:g} mm)"
        self.start_job(pane, name, self.session.jog, axis, direction, motion=True, describe=what)

    def action_step(self, delta: int) -> None:
        self.session.change_step(delta)
        self.query_one("#pane-cell", CellPane).show_step()

    def action_gripper(self, open_fingers: bool) -> None:
        name = "gripper open" if open_fingers else "gripper close"
        self.start_job(
            self.pane("cell"), name, self.session.move_gripper, open_fingers, motion=True, describe=name
        )

    def action_free_drive(self) -> None:
        enable = not self.session.free_drive
        self.start_job(
            self.pane("cell"), "free drive", self.session.set_free_drive, enable, motion=enable,
            describe="switch the arm to free drive (hand guiding)",
        )  # fmt: skip

    def action_doctor(self, move: bool) -> None:
        what = "the doctor's test moves (arm 5 mm up and back, gripper open-close-open)"
        self.start_job(
            self.pane("cell"), "doctor", doctor_job, self.session, move, motion=move, describe=what
        )

    def action_save_p0(self) -> None:
        self.query_one("#pane-teach", TeachPane).save(from_object=False)

    def action_p0_from_object(self) -> None:
        self.query_one("#pane-teach", TeachPane).save(from_object=True)

    def action_collect_start(self) -> None:
        self.query_one("#pane-collect", CollectPane).start()

    def action_collect_resume(self) -> None:
        self.query_one("#pane-collect", CollectPane).resume()

    def action_collect_check(self) -> None:
        self.query_one("#pane-collect", CollectPane).check()

    def action_train_start(self) -> None:
        self.query_one("#pane-train", TrainPane).start()

    def action_trial_one(self) -> None:
        self.query_one("#pane-trials", TrialsPane).start(batch=False)

    def action_trial_batch(self) -> None:
        self.query_one("#pane-trials", TrialsPane).start(batch=True)

    def action_trial_log(self) -> None:
        self.query_one("#pane-trials", TrialsPane).open_log()

    def action_dry_run(self) -> None:
        dry_run.toggle(self)

    async def action_quit(self) -> None:
        """Stop jobs, stop the arm, close camera, gripper and arm, then exit."""
        if self._quitting:
            return
        self._quitting = True
        self.notify("stopping motion and disconnecting the cell", timeout=5)
        self.run_worker(
            self.session.shutdown, name="shutdown", group="shutdown", thread=True, exit_on_error=False
        )
