"""The TUI's dry-run switch (``w``, ``python -m app tui --twin``; issue #17 item 4).

In dry-run mode the session's cell is the twin of the real profile (``app.workflows.dry_run.twin_of``,
its object under the real cell's saved P0), and the Teach, Collect and Trials jobs are the CLI's dry
runs (``app.workflows.dry_run_jobs``): each on its own recorded twin, in its own folder under
DATA_ROOT/dry_runs/, the real data only read. Nothing of this opens a socket to the robot, the gripper
or the camera. ``w`` again closes the twin and connects the real cell (whose first motion asks again).
The stop key works as everywhere: the dry runs' stop latch is the session's stop event.
"""

from __future__ import annotations

import logging
from functools import partial
from typing import TYPE_CHECKING, Any

from rich.text import Text

from app.config.schema import Profile
from app.control.trials import TrialOptions
from app.errors import AppError, ConfigError
from app.ui.keys import STOP_KEYS_TEXT
from app.ui.trials_flow import TrialLive
from app.workflows.dry_run import stand_in, twin_of
from app.workflows.dry_run_jobs import DryRun, dry_run_collect, dry_run_teach, dry_run_trials
from app.workflows.p0_store import p0_path, read_p0_file
from app.workflows.trials import StageFamilies

if TYPE_CHECKING:  # the app imports this module
    from app.ui.app import OperatorApp
    from app.ui.screens.base import Pane
    from app.ui.session import Session

log = logging.getLogger(__name__)

KEY = "w"
LEAVING_REAL = (
    "DRY RUN on the twin of %s: the real cell closes, nothing connects to the robot; teach, collect and "
    "trials run as dry runs (%s to leave)"
)
# Where each pane shows how its job ended (the dry run's summary replaces the job's usual outcome).
RESULT_FIELD = {"pane-teach": "#teach-msg", "pane-collect": "#collect-report", "pane-trials": "#trials-live"}


# --- the mode -------------------------------------------------------------------------------------------


def mode_title(session: Session) -> str:
    """The app's title: which cell the keys act on, in words no operator can misread."""
    real = session.real_profile
    if session.dry_run:
        return f"DRY RUN on the twin of {real.name} (nothing connects to the robot)"
    return f"{real.name} ({'REAL ROBOT' if real.kind == 'real' else 'twin'})"


def twin_profile(session: Session, object_name: str) -> Profile:
    """The twin of the real profile, ``object_name``'s stand-in under the real cell's saved P0 (as the
    CLI's dry runs build it); without a readable P0 the object stands where the profile puts it."""
    real = session.real_profile
    p0 = None
    try:
        path = p0_path(session.data_root, object_name)
        if path.is_file():
            p0 = read_p0_file(path)
    except AppError as exc:  # a bad name or a damaged file: the twin still opens, the log says why
        log.warning(
            "dry run: the P0 of %r is not used (%s); the twin's object stands at its place", object_name, exc
        )
    return twin_of(real, p0, stand_in(object_name, real))


def start_in_dry_run(session: Session, object_name: str | None = None) -> None:
    """``tui --twin``: the session will open the twin of its real profile instead of the real cell."""
    real = session.real_profile
    if real.kind == "sim":
        log.warning("--twin: profile %s already is the twin; it opens as it is", real.name)
        return
    twin = twin_profile(session, object_name or real.scene.object)
    session.switch_cell(twin, dry_run=True, connect=False)  # the app's connect opens it
    log.warning("DRY RUN on the twin of %s: nothing connects to the robot (%s to leave)", real.name, KEY)


def toggle(app: OperatorApp) -> None:
    """The ``w`` key: into dry-run mode, or back to the real cell; on a twin profile only a log line."""
    s = app.session
    real = s.real_profile
    if real.kind == "sim":
        log.info(
            "dry run: profile %s already is the twin (%s switches a real profile to its twin)", real.name, KEY
        )
        app.notify("this already is the twin: nothing to switch", timeout=4)
        return
    refusal = _refusal(app)
    if refusal:
        app.notify(refusal, title="dry run not switched", severity="warning", timeout=5)
        return
    s.switching = True  # from this key on no job starts on the cell being closed
    target = "the REAL cell" if s.dry_run else f"the twin of {real.name}"
    app.notify(f"switching to {target}", timeout=4)
    app.run_worker(
        partial(switch, s, app.selected_object), name="dry run switch", group="connect", thread=True,
        exit_on_error=False,
    )  # fmt: skip


def _refusal(app: OperatorApp) -> str:
    s = app.session
    if s.switching:
        return "the cell is being switched already: wait for the header to show the new mode"
    busy = s.jobs.current()
    if busy is not None or any(w.group == "jobs" and not w.is_finished for w in app.workers):
        name = busy.name if busy is not None else "a job"
        return f"{name} is running: wait for it or stop it ({STOP_KEYS_TEXT}), then press {KEY} again"
    if app.screen is not app.main_screen:
        return f"a dialog is open: answer or close it first, then press {KEY} again"
    return ""


def switch(session: Session, object_name: str) -> None:
    """Close the open cell and open the other one (a worker: the real cell may take seconds)."""
    real = session.real_profile
    try:
        if session.dry_run:
            host = real.arm.host
            log.warning(
                "dry run off: the twin closes, the REAL cell %s (arm at %s) connects", real.name, host
            )
            session.switch_cell(real, dry_run=False)
        else:
            twin = twin_profile(session, object_name)
            log.warning(LEAVING_REAL, real.name, KEY)
            session.switch_cell(twin, dry_run=True)
    finally:
        session.switching = False


# --- the jobs (the panes' jobs route here in dry-run mode) ------------------------------------------------


def teach_job(
    session: Session, object_name: str, grasp_depth_m: float, open_mm: float, from_object: bool = False
) -> DryRun:
    """``teach --twin``: the twin arm at the real P0, P0 taught into the dry run's folder."""
    with session.jobs.run("teach", motion=False) as job:
        job.result = _logged(dry_run_teach(
            session.real_profile, session.paths, object_name, from_object=from_object,
            grasp_depth_m=grasp_depth_m, open_mm=open_mm,
        ))  # fmt: skip
        return job.result


def collect_job(
    session: Session, object_name: str, family: str, samples: int | None, seed: int = 0,
    resume_dir: Any = None, workers: int | None = None,
) -> DryRun:  # fmt: skip
    """``collect --twin``: the family's planned segments checked, then the collection in the dry run's
    folder; the stop key ends it like a real one."""
    if resume_dir:
        raise ConfigError(
            f"a dry run never resumes a run ({resume_dir}): start a new one (n), or leave dry-run mode "
            f"({KEY}) and resume it on the real cell"
        )
    if workers:
        raise ConfigError("a dry run collects in one process, on its own twin: leave the workers field blank")
    with session.jobs.run("collect", motion=True) as job:
        job.progress = None

        def progress(p: Any) -> None:
            job.progress = p  # latest value only: the Collect pane's bar reads it

        job.result = _logged(dry_run_collect(
            session.real_profile, session.paths, object_name, family, samples=samples, seed=seed,
            cancel=session.stop_event, progress=progress,
        ))  # fmt: skip
        return job.result


def trials_job(
    session: Session, object_name: str, n: int, yaw_range_deg: float, seed: int, rotation: bool = False,
    refine: bool = True, fusion: bool | None = None,
) -> DryRun:  # fmt: skip
    """``trials --twin``: start and grasp poses checked, then the batch with its log in the dry run's
    folder (the models from the session's model store)."""
    real = session.real_profile
    options = TrialOptions(
        n=int(n), seed=int(seed), yaw_range_deg=float(yaw_range_deg) if rotation else 0.0,
        fusion=real.controller.fusion if fusion is None else bool(fusion), refine=refine,
    )  # fmt: skip
    with session.jobs.run("trials", motion=True) as job:
        job.progress = TrialLive(0, options.n)

        def finished_one(p: Any) -> None:
            done = p.index + 1
            job.progress = TrialLive(
                min(done, options.n - 1), options.n, "next trial" if done < options.n else "done"
            )

        job.result = _logged(dry_run_trials(
            real, session.paths, object_name, options, families=StageFamilies.of(real.controller, rotation),
            cancel=session.stop_event, progress=finished_one,
        ))  # fmt: skip
        return job.result


def _logged(dry: DryRun) -> DryRun:
    """The report's summary in the log, line by line (the Logs pane), the files' paths last."""
    level = logging.INFO if dry.report.get("ok") else logging.WARNING
    for line in dry.text.splitlines():
        log.log(level, "%s", line)
    return dry


def show_ended(owner: Pane, result: Any) -> bool:
    """A dry run's end in the pane that started it: OK or PROBLEMS, the outcome, where the report and
    the plot are. False for any other result (the pane shows it itself)."""
    if not isinstance(result, DryRun):
        return False
    r, files = result.report, result.report["files"]
    ok = bool(r.get("ok"))
    head = f"DRY RUN {'OK' if ok else 'PROBLEMS'}: {r.get('outcome', '-')}"
    lines = [f"problem: {p}" for p in r.get("problems", [])[:3]]
    lines += [f"report {files['report']}", f"plot {files['plot']}"]
    selector = RESULT_FIELD.get(owner.id or "")
    if selector is not None:
        owner.show_text(
            selector, Text.assemble((head, "green" if ok else "bold yellow"), "\n" + "\n".join(lines))
        )
    owner.app.notify(
        f"{head}\nreport {files['report']} (the summary is in the Logs pane)", title="dry run",
        severity="information" if ok else "warning", timeout=10,
    )  # fmt: skip
    return True
