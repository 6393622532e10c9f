"""The operator session: owns the cell, the stop latch and the jobs; the TUI's widgets only talk to it.

Everything here is plain Python (no Textual): the TUI calls these methods from thread workers and reads
:meth:`Session.snapshot` and :attr:`Session.jobs` from a timer. Motion goes through the same layers the
CLI uses: the cell's one guarded arm + ``CartesianMotion`` for jogs, the workflows for collection and
trials, ``app.learn.train`` for training. The stop key calls :meth:`Session.halt` from the UI thread: it sets
the shared stop event that every motion loop checks each cycle and stops the arm at once.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from pathlib import Path

import numpy as np

from app.cell_factory import OpenedCell
from app.config.schema import Profile
from app.control.motion import DEFAULT_WATCHDOG_PERIODS, CartesianMotion, GuardedArm, MoveResult
from app.errors import HardwareError, SafetyError
from app.geometry import matrix_to_pose, pose_to_matrix, rot_z
from app.hw.contracts import GripperState, GroundTruth
from app.ui.cellbuild import DEVICES, DeviceLink, SessionCell, build_session_cell
from app.ui.jobs import JobBoard, JobBusyError
from app.ui.monitor import CellMonitor, CellSnapshot
from app.workflows.p0_store import DEFAULT_DATA_ROOT
from app.workflows.paths import Paths

log = logging.getLogger(__name__)

JOG_STEPS_M = (0.001, 0.005, 0.01, 0.05)
JOG_STEPS_RAD = tuple(np.radians((1.0, 2.0, 5.0, 15.0)))
JOG_SPEED_MPS = 0.05  # jogs are slow whatever the profile allows: the operator is watching the tool
JOG_ROT_SPEED_RADPS = 0.3
JOG_AXES = ("x", "y", "z", "yaw")
SHUTDOWN_WAIT_S = 10.0
# On the twin the control loop shares one interpreter and the CPU with the physics thread and the UI: a
# stalled cycle only pauses the simulated arm, so jogs there tolerate longer gaps. The real arm keeps the
# motion core's default watchdog.
TWIN_JOG_WATCHDOG_PERIODS = 100.0


def jog_target(tcp_pose_in_base: np.ndarray, axis: str, amount: float) -> np.ndarray:
    """The TCP pose moved by ``amount`` (m along a base axis, or rad of yaw about base z at the TCP)."""
    if axis not in JOG_AXES:
        raise SafetyError(f"unknown jog axis {axis!r}: use one of {', '.join(JOG_AXES)}")
    t = pose_to_matrix(np.asarray(tcp_pose_in_base, dtype=float))
    if axis == "yaw":
        t[:3, :3] = rot_z(amount) @ t[:3, :3]
    else:
        t[JOG_AXES.index(axis), 3] += amount
    return matrix_to_pose(t)


class Session:
    """One launch of the operator UI on one profile."""

    def __init__(
        self,
        profile: Profile,
        data_root: str | Path = DEFAULT_DATA_ROOT,
        models_root: str | Path = "models",
        trials_root: str | Path | None = None,
    ) -> None:
        self.profile = profile  # the open cell's: the twin's in dry-run mode
        self.real_profile = profile  # the profile the UI was started on (the dry-run switch keeps it)
        self.dry_run = False  # the cell is the twin of real_profile (app.ui.dry_run): nothing real connects
        self.switching = False  # the dry-run switch is closing one cell and opening the other
        self.data_root = Path(data_root)
        self.models_root = Path(models_root)
        self.trials_root = Path(profile.trials.log_dir if trials_root is None else trials_root)
        self.paths = Paths(self.data_root, self.models_root, self.trials_root)
        self.stop_event = threading.Event()
        self.jobs = JobBoard(self.stop_event)
        self.motion_confirmed = False
        self.free_drive = False
        self.step_index = 1
        self._sc: SessionCell | None = None
        self._monitor: CellMonitor | None = None
        self._connect_error = ""
        self._closed = False
        self._close_lock = threading.Lock()
        self._cell_lock = threading.RLock()  # connect, the dry-run switch and shutdown: one at a time
        move = profile.motion
        self.jog_motion_cfg = dataclasses.replace(
            move,
            max_speed_mps=min(move.max_speed_mps, JOG_SPEED_MPS),
            max_rot_speed_radps=min(move.max_rot_speed_radps, JOG_ROT_SPEED_RADPS),
        )

    # --- the cell ----------------------------------------------------------------------------------

    @property
    def is_real(self) -> bool:
        return self.profile.kind == "real"

    @property
    def connected(self) -> bool:
        return self._sc is not None and not self.switching

    @property
    def cell(self) -> OpenedCell:
        if self._sc is None:
            why = f": {self._connect_error}" if self._connect_error else ""
            raise HardwareError(
                f"the cell is not connected yet{why}; wait for the connection or restart the UI"
            )
        return self._sc.cell

    @property
    def gate(self) -> GuardedArm:
        """The cell's guarded arm (stop latch + safety filter): every motion of the session."""
        return self.cell.guard

    @property
    def twin(self) -> GroundTruth | None:
        """The twin's ground truth (object shown, its pose, placing it); None on the real cell."""
        return None if self._sc is None else self._sc.cell.truth

    def connect(self) -> None:
        """Build the twin or connect the real devices (blocking: run it in a worker), then start reading."""
        with self._cell_lock:
            if self._sc is not None or self._closed:
                return
            try:
                self._sc = build_session_cell(self.profile, self.stop_event)
            except Exception as exc:
                self._connect_error = str(exc)
                raise
            self._monitor = CellMonitor(self._sc.cell)
            self._monitor.read_once()
            self._monitor.start()

    def switch_cell(self, profile: Profile, dry_run: bool, connect: bool = True) -> None:
        """Close the open cell (the arm stopped first) and open ``profile``'s instead: the dry-run switch
        (blocking: run it in a worker; ``connect`` False: opened later, by ``connect``). A real cell
        opened again asks before its first motion again."""
        with self._cell_lock:
            if self.jobs.current() is not None:
                raise JobBusyError("the cell cannot be switched while a job runs: stop it (space) first")
            self.switching = True  # the panes stop reading the cell, no job starts on it
            try:
                if self._sc is not None:
                    if self.free_drive:
                        self._end_free_drive()
                    self._close_cell(self._sc)
                    self._sc, self._monitor = None, None
                self.profile, self.dry_run = profile, dry_run
                self.motion_confirmed = False
                self._connect_error = ""
                if connect:
                    self.connect()
            finally:
                self.switching = False

    def links(self) -> dict[str, DeviceLink]:
        if self._sc is None:
            state = "offline" if self._connect_error else "connecting"
            return {name: DeviceLink(state, self._connect_error) for name in DEVICES}
        return dict(self._sc.links)

    def snapshot(self) -> CellSnapshot | None:
        return None if self._monitor is None else self._monitor.snapshot()

    def path_xyz(self) -> np.ndarray:
        return np.zeros((0, 3)) if self._monitor is None else self._monitor.path_xyz()

    def clear_path(self) -> None:
        if self._monitor is not None:
            self._monitor.clear_path()

    # --- safety ------------------------------------------------------------------------------------

    def halt(self, reason: str = "stop key") -> None:
        """Stop every motion now: set the shared stop event, stop the arm, stop the gripper."""
        if self._sc is None:
            self.stop_event.set()
            return
        self._sc.gate.halt()
        try:
            self._sc.cell.gripper.stop()
        except Exception as exc:  # the arm is what matters; a gripper that cannot stop is logged
            log.warning("gripper stop failed: %s", exc)
        if self.free_drive:
            self._end_free_drive()
        log.warning("STOP (%s): motion halted", reason)

    def release_stop(self) -> None:
        """The operator's next action after a stop: motion may be commanded again.

        The UI calls it in its own thread just before it launches a job, in order with the key presses,
        so a stop key pressed after the launch always wins. Refused while a job still runs.
        """
        if self.jobs.current() is None:
            self.stop_event.clear()

    def needs_confirmation(self) -> bool:
        """True on a REAL profile until the operator confirmed the first motion of this launch."""
        return self.is_real and not self.motion_confirmed

    def confirm_motion(self) -> None:
        self.motion_confirmed = True
        log.warning("operator confirmed motion on the REAL cell (profile %s)", self.profile.name)

    def require_motion(self, what: str, allow_free_drive: bool = False) -> None:
        if self.needs_confirmation():
            raise SafetyError(
                f"{what} refused: this is the REAL cell and the first motion of this launch was not "
                "confirmed; confirm it in the dialog first"
            )
        if self.free_drive and not allow_free_drive:
            raise SafetyError(f"{what} refused: free drive is on; end free drive (f) first")

    # --- Cell actions (blocking: call them from a worker) --------------------------------------------

    @property
    def jog_step(self) -> tuple[float, float]:
        return JOG_STEPS_M[self.step_index], JOG_STEPS_RAD[self.step_index]

    def change_step(self, delta: int) -> tuple[float, float]:
        self.step_index = int(np.clip(self.step_index + delta, 0, len(JOG_STEPS_M) - 1))
        return self.jog_step

    def jog(self, axis: str, direction: int) -> MoveResult:
        """Move the TCP one step along ``axis`` (x, y, z of the base frame, or yaw) through the gate."""
        self.require_motion("jog")
        step_m, step_rad = self.jog_step
        amount = (step_rad if axis == "yaw" else step_m) * (1 if direction >= 0 else -1)
        self.cell  # noqa: B018 - raises HardwareError naming why while the cell is not connected
        with self.jobs.run(f"jog {axis}{'+' if direction >= 0 else '-'}", motion=True) as job:
            safe_arm = self.gate
            target = jog_target(safe_arm.stream_start_pose(), axis, amount)
            watchdog = TWIN_JOG_WATCHDOG_PERIODS if self.profile.kind == "sim" else DEFAULT_WATCHDOG_PERIODS
            motion = CartesianMotion(
                safe_arm, self.jog_motion_cfg, cancel_event=self.stop_event, watchdog_periods=watchdog
            )
            try:
                job.result = motion.move_to(target)
            finally:
                safe_arm.stop()  # a jog is one discrete move: never leave the arm streaming
            return job.result

    def move_gripper(self, open_fingers: bool) -> GripperState:
        self.require_motion("gripper move")
        g = self.profile.gripper
        gripper = self.cell.gripper
        width = min(g.open_width_mm, gripper.max_width_mm) if open_fingers else 0.0
        with self.jobs.run("gripper open" if open_fingers else "gripper close", motion=True) as job:
            job.result = gripper.move(width, min(g.grip_force_n, gripper.max_force_n), wait=True)
            return job.result

    def set_free_drive(self, enabled: bool) -> None:
        """Hand-guiding on the real arm (the twin holds its pose and says so in the log)."""
        if enabled:
            self.require_motion("free drive")
        with self.jobs.run("free drive on" if enabled else "free drive off", motion=True):
            self.cell.arm.set_free_drive(enabled)
            self.free_drive = enabled

    def _end_free_drive(self) -> None:
        try:
            self.cell.arm.set_free_drive(False)
        except Exception as exc:  # keep the stop going; the operator sees this in the log
            log.error("ending free drive failed: %s", exc)
        self.free_drive = False

    # --- shutdown ----------------------------------------------------------------------------------

    def shutdown(self, timeout_s: float = SHUTDOWN_WAIT_S) -> None:
        """Stop jobs, stop the arm, then close camera, gripper and arm, in that order. Idempotent."""
        with self._close_lock:
            if self._closed:
                return
            self._closed = True
        self.halt("shutdown")
        if not self.jobs.wait_idle(timeout_s):
            log.error("a job did not end within %.0f s of the stop; closing the devices anyway", timeout_s)
        with self._cell_lock:  # a dry-run switch under way finishes first; its cell is closed here
            if self._sc is None:
                return
            self._close_cell(self._sc)
        log.info("session closed: camera, gripper and arm disconnected")

    def _close_cell(self, sc: SessionCell) -> None:
        """Stop the arm, stop reading, then close camera, gripper and arm."""
        try:
            sc.gate.stop()
        except Exception as exc:
            log.error("arm stop before closing the cell failed: %s", exc)
        if self._monitor is not None:
            self._monitor.stop()
        sc.close()
