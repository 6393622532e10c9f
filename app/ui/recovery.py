"""After a protective stop: why it stopped, the unlock (UR allows it 5 s after the stop), and what
resuming the interrupted job means. Plain Python (no Textual): the TUI's recovery dialog calls it.

The robot stopped itself; nothing here moves it. Unlocking asks the controller's dashboard to release
the stop, then reconnects the arm driver (its control script ended with the stop) and clears the
operator's stop latch. Resuming is the job's own: a collection resumes its dataset (the segment the
stop cut is redone, the samples before it are kept); other jobs are started again by the operator.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from app.errors import HardwareError
from app.hw import ur5e_probe as probe
from app.ui.jobs import JobRecord
from app.ui.session import Session

UNLOCK_DELAY_S = 5.0  # UR refuses "unlock protective stop" sooner; the wait is for the inspection
STOPS = ("PROTECTIVE_STOP", "SAFEGUARD_STOP")


@dataclass(frozen=True)
class SafetyStop:
    status: str  # the arm's safety status, e.g. PROTECTIVE_STOP
    why: str  # what the failed job said (the driver's fault text)
    seen_at_s: float  # time.monotonic() when the stop was seen
    job: str  # the interrupted job's name
    resume_dir: str  # a collection's dataset folder to resume ('' = nothing to resume)

    def unlock_in_s(self, now_s: float | None = None) -> float:
        """Seconds until UR accepts the unlock (0 when it may be tried now)."""
        now = time.monotonic() if now_s is None else now_s
        return max(0.0, UNLOCK_DELAY_S - (now - self.seen_at_s))

    @property
    def resume_text(self) -> str:
        if self.resume_dir:
            return f"resume the collection in {self.resume_dir} (the cut segment is redone)"
        return f"nothing to resume: start {self.job} again when ready"


def safety_stop_of(
    session: Session, record: JobRecord | None, error: BaseException | str
) -> SafetyStop | None:
    """The safety stop that ended ``record``'s job, or None when the arm is not in one (or on the twin,
    which has no protective stops)."""
    if not session.is_real or not session.connected:
        return None
    try:
        state = session.gate.peek_state()
    except HardwareError:
        return None
    if state.safety_status not in STOPS:
        return None
    resume_dir = ""
    if record is not None and record.name == "collect" and record.history:
        resume_dir = str(record.history[0])
    return SafetyStop(
        status=state.safety_status, why=str(error), seen_at_s=time.monotonic(),
        job=record.name if record is not None else "the job", resume_dir=resume_dir,
    )  # fmt: skip


def unlock(session: Session, stop: SafetyStop) -> str:
    """Release the stop on the controller and reconnect the arm; HardwareError says what to do when it
    cannot (too early, the cause still present, the controller unreachable)."""
    wait_s = stop.unlock_in_s()
    if wait_s > 0:
        raise HardwareError(
            f"UR allows the unlock {UNLOCK_DELAY_S:.0f} s after a protective stop: inspect the cell, then "
            f"try again in {wait_s:.1f} s"
        )
    if stop.status != "PROTECTIVE_STOP":
        raise HardwareError(
            f"the arm is in {stop.status}: clear its cause (a safeguard input, a door) at the cell; it "
            "cannot be unlocked from here"
        )
    answer = probe.unlock_protective_stop(session.profile.arm.host, session.profile.arm.connect_timeout_s)
    driver = session.gate.raw
    reconnect = getattr(driver, "reconnect", None)
    if reconnect is not None:
        reconnect()  # the control script ended with the stop: start it again
    session.gate.stop()  # a fresh stream starts from the measured pose
    session.release_stop()
    state = session.gate.peek_state()
    if not state.motion_allowed:
        raise HardwareError(
            f"unlocked ({answer}), but the arm does not allow motion yet (safety {state.safety_status}, "
            f"mode {state.robot_mode}): check the pendant"
        )
    return answer
