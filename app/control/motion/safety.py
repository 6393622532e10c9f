"""The one safety filter and the one gate (``SafeArm``) every motion command passes.

``SafetyFilter.check`` judges a TCP setpoint against the profile's ``[safety]`` section: a workspace box,
a height floor and the largest translation/rotation step per cycle relative to the last sent setpoint.
A command outside is clamped or refused (``safety.on_violation``, or a per-call override) and the
decision says why. ``SafeArm`` wraps any ``Arm`` (twin or real, only the contract is used): before each
command it checks that the arm allows motion, runs the filter, sends what the filter allows and keeps
the last sent pose and the clamp/refusal counts.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from app.config.schema import SafetyConfig
from app.errors import ConfigError, HardwareError, SafetyError
from app.geometry import matrix_to_rotvec, rotation_angle_between, rotvec_to_matrix
from app.hw.contracts import Arm, ArmState

log = logging.getLogger(__name__)

Action = Literal["pass", "clamp", "refuse"]
_SLACK = 1e-12  # a command exactly on a limit passes


@dataclass(frozen=True)
class SafetyDecision:
    pose_to_send: np.ndarray | None  # None when refused: nothing may be sent
    action: Action
    reason: str = ""  # empty on "pass"
    violations: tuple[str, ...] = field(default=())  # workspace, height, step_m, step_rad, not_finite


def _as_pose(values, what: str) -> np.ndarray | None:
    pose = np.asarray(values, dtype=float).reshape(-1)
    if pose.shape != (6,):
        raise SafetyError(f"{what} must be a 6-vector [x, y, z, rx, ry, rz], got shape {pose.shape}")
    return pose if np.all(np.isfinite(pose)) else None


class SafetyFilter:
    """Workspace box, height floor and per-cycle step limits from a :class:`SafetyConfig`."""

    def __init__(self, cfg: SafetyConfig) -> None:
        lo, hi = np.array(cfg.workspace_min_m, dtype=float), np.array(cfg.workspace_max_m, dtype=float)
        if np.any(lo >= hi):
            raise ConfigError(
                f"safety.workspace_min_m {list(lo)} must be below workspace_max_m {list(hi)} on every axis: "
                "fix the [safety] section of the profile"
            )
        if cfg.min_tcp_height_m >= hi[2]:
            raise ConfigError(
                f"safety.min_tcp_height_m = {cfg.min_tcp_height_m} m leaves no room under the workspace top "
                f"{hi[2]} m: lower the floor or raise workspace_max_m"
            )
        self.cfg = cfg
        self._lo, self._hi = lo, hi
        self._lo_clamp = lo.copy()
        self._lo_clamp[2] = max(lo[2], cfg.min_tcp_height_m)
        self._last_clamp_kinds: tuple[str, ...] = ()

    def check(
        self,
        target_pose: np.ndarray,
        last_sent_pose: np.ndarray,
        on_violation: Action | None = None,
    ) -> SafetyDecision:
        """Judge ``target_pose`` (base frame) against the limits, steps measured from ``last_sent_pose``."""
        mode = on_violation or self.cfg.on_violation
        if mode not in ("clamp", "refuse"):
            raise SafetyError(f"on_violation must be 'clamp' or 'refuse', got {mode!r}")
        target = _as_pose(target_pose, "target_pose")
        last = _as_pose(last_sent_pose, "last_sent_pose")
        if target is None or last is None:
            which = "target pose" if target is None else "last sent pose"
            return self._refuse(f"the {which} contains NaN or infinity", ("not_finite",))
        kinds: list[str] = []
        reasons: list[str] = []
        position = self._limit_position(target[:3], kinds, reasons)
        position = self._limit_translation_step(position, last[:3], kinds, reasons)
        rotation = self._limit_rotation_step(target[3:], last[3:], kinds, reasons)
        if not kinds:
            self._last_clamp_kinds = ()
            return SafetyDecision(target.copy(), "pass")
        reason = "; ".join(reasons)
        if mode == "refuse":
            return self._refuse(reason, tuple(kinds))
        decided = np.concatenate([position, rotation])
        self._log_clamp(tuple(kinds), reason)
        return SafetyDecision(decided, "clamp", reason, tuple(kinds))

    def _refuse(self, reason: str, kinds: tuple[str, ...]) -> SafetyDecision:
        self._last_clamp_kinds = ()
        log.warning("safety filter refused a command: %s", reason)
        return SafetyDecision(None, "refuse", reason, kinds)

    def _log_clamp(self, kinds: tuple[str, ...], reason: str) -> None:
        # A stream may be clamped for hundreds of cycles in a row: log the start of each run loudly.
        level = logging.DEBUG if kinds == self._last_clamp_kinds else logging.WARNING
        log.log(level, "safety filter clamped a command: %s", reason)
        self._last_clamp_kinds = kinds

    def _limit_position(self, p: np.ndarray, kinds: list[str], reasons: list[str]) -> np.ndarray:
        for axis, name in enumerate("xyz"):
            if p[axis] < self._lo[axis] - _SLACK or p[axis] > self._hi[axis] + _SLACK:
                reasons.append(
                    f"TCP {name} = {p[axis]:.4f} m is outside the workspace box "
                    f"[{self._lo[axis]:.4f}, {self._hi[axis]:.4f}] m (safety.workspace_min_m/max_m)"
                )
                if "workspace" not in kinds:
                    kinds.append("workspace")
        if p[2] < self.cfg.min_tcp_height_m - _SLACK:
            kinds.append("height")
            reasons.append(
                f"TCP z = {p[2]:.4f} m is below the height floor {self.cfg.min_tcp_height_m:.4f} m "
                "(safety.min_tcp_height_m)"
            )
        return np.clip(p, self._lo_clamp, self._hi)

    def _limit_translation_step(
        self, p: np.ndarray, last_p: np.ndarray, kinds: list[str], reasons: list[str]
    ) -> np.ndarray:
        delta = p - last_p
        step_m = float(np.linalg.norm(delta))
        if step_m <= self.cfg.max_step_m + _SLACK:
            return p
        kinds.append("step_m")
        reasons.append(
            f"a {step_m * 1e3:.2f} mm step from the last setpoint exceeds {self.cfg.max_step_m * 1e3:.2f} mm "
            "per cycle (safety.max_step_m)"
        )
        return last_p + delta * (self.cfg.max_step_m / step_m)

    def _limit_rotation_step(
        self, rotvec: np.ndarray, last_rotvec: np.ndarray, kinds: list[str], reasons: list[str]
    ) -> np.ndarray:
        r_last, r_target = rotvec_to_matrix(last_rotvec), rotvec_to_matrix(rotvec)
        step_rad = rotation_angle_between(r_last, r_target)
        if step_rad <= self.cfg.max_step_rad + _SLACK:
            return rotvec.copy()
        kinds.append("step_rad")
        reasons.append(
            f"a {step_rad:.4f} rad rotation step from the last setpoint exceeds "
            f"{self.cfg.max_step_rad:.4f} rad per cycle (safety.max_step_rad)"
        )
        # Along the geodesic from the last orientation, max_step_rad of the way (tool-frame offset).
        offset = matrix_to_rotvec(r_last.T @ r_target)
        partial = rotvec_to_matrix(offset * (self.cfg.max_step_rad / step_rad))
        return matrix_to_rotvec(r_last @ partial)


def _why_motion_blocked(state: ArmState) -> str:
    reasons = []
    if not state.connected:
        reasons.append("the connection to the arm is lost (check the cable/network and reconnect)")
    if state.safety_status != "NORMAL":
        reasons.append(
            f"safety status is {state.safety_status} "
            "(clear it on the teach pendant once the cause is removed)"
        )
    if state.robot_mode != "RUNNING":
        reasons.append(f"robot mode is {state.robot_mode} (power on and release the brakes)")
    if not state.program_running:
        reasons.append("the control program is not running (restart the external control / remote session)")
    return "; ".join(reasons) or "the arm does not allow motion"


class SafeArm:
    """The gate: every motion command goes through :meth:`servo`; only the contract is used."""

    def __init__(self, arm: Arm, safety_filter: SafetyFilter) -> None:
        self._arm = arm
        self.safety_filter = safety_filter
        self.latest_state: ArmState | None = None
        self.last_sent_pose: np.ndarray | None = None
        self.last_decision: SafetyDecision | None = None
        self.sent_count = 0
        self.clamp_count = 0
        self.refusal_count = 0
        self._state_fresh = False  # latest_state was read during the current cycle
        self._step_reference: np.ndarray | None = None  # last setpoint of the live stream

    @property
    def period_s(self) -> float:
        return float(self._arm.period_s)

    @property
    def tolerated_gap_s(self) -> float:
        """How long one cycle of the motion loop may last without harm: 0 for an arm that needs a
        setpoint every period; the servo process (``app.control.rt``) holds the last one meanwhile."""
        return float(getattr(self._arm, "tolerated_gap_s", 0.0))

    @property
    def streaming(self) -> bool:
        """True between the first command and the next :meth:`stop`."""
        return self._step_reference is not None

    def read_state(self) -> ArmState:
        self.latest_state = self._arm.read_state()
        self._state_fresh = True
        return self.latest_state

    def stream_start_pose(self) -> np.ndarray:
        """Where a new motion starts: the last setpoint while streaming, else the measured TCP pose.

        Always reads the state afresh: between two motions something else (a gripper move on the
        twin's fast clock) may have advanced the cell clock, so a cached read would be stale.
        """
        state = self.read_state()
        if self._step_reference is not None:
            return self._step_reference.copy()
        return np.array(state.tcp_pose_in_base, dtype=float)

    def servo(self, tcp_pose_in_base: np.ndarray, on_violation: Action | None = None) -> np.ndarray:
        """Check and send one setpoint; returns the pose actually sent.

        Raises HardwareError (after stopping the arm) when the arm does not allow motion, and
        SafetyError with the filter's reason when the command is refused (nothing is sent).
        """
        state = self.cycle_state()
        if not state.motion_allowed:
            self._stop_quietly()
            raise HardwareError(f"motion stopped: {_why_motion_blocked(state)}; the arm was told to stop")
        reference = self._step_reference if self._step_reference is not None else state.tcp_pose_in_base
        decision = self.safety_filter.check(tcp_pose_in_base, reference, on_violation)
        self.last_decision = decision
        if decision.action == "refuse":
            self.refusal_count += 1
            raise SafetyError(
                f"command refused by the safety filter: {decision.reason}. Send a target inside the limits "
                "or change the profile's [safety] section"
            )
        if decision.action == "clamp":
            self.clamp_count += 1
        sent = decision.pose_to_send
        assert sent is not None  # only a refusal carries no pose, and it raised above
        self._arm.servo_tcp(sent.copy())
        sent.setflags(write=False)
        self.last_sent_pose = self._step_reference = sent
        self.sent_count += 1
        return sent

    def wait_period(self) -> None:
        self._arm.wait_period()
        self._state_fresh = False

    def stop(self) -> None:
        """Stop the arm; the next command's step limit is measured from the measured pose again."""
        self._step_reference = None
        self._state_fresh = False  # stopping changes what the arm reports
        self._arm.stop()

    def cycle_state(self) -> ArmState:
        """The state of the current cycle: read once after each ``wait_period``, then reused until the
        cycle ends (``wait_period``) or the arm is stopped; a new motion reads afresh
        (``stream_start_pose``). The cycle, not the wall clock, decides: on a slow machine a cycle may
        last longer than its period, and its one state read stays the truth of that cycle."""
        if self._state_fresh and self.latest_state is not None:
            return self.latest_state
        return self.read_state()

    def _stop_quietly(self) -> None:
        try:
            self.stop()
        except Exception:  # the arm may be unreachable; the reason we stop matters more than this
            log.exception("stopping the arm failed")
