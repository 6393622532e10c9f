"""Motion: the one safety filter, jerk-limited Cartesian moves and streams (Ruckig), loop timing.

Every other control package moves the arm through what this one exports; nothing here knows of
collection, grasping or trials.
"""

from app.control.motion.cartesian import (
    CartesianMotion,
    CartesianSamples,
    MoveResult,
    ServoStream,
    plan_cartesian,
    sample_cartesian,
)
from app.control.motion.guarded import GuardedArm, StateListener, StopLatch, guarded_arm
from app.control.motion.loop import DEFAULT_WATCHDOG_PERIODS, LoopStats, LoopTimer
from app.control.motion.safety import SafeArm, SafetyDecision, SafetyFilter

__all__ = [
    "DEFAULT_WATCHDOG_PERIODS",
    "CartesianMotion",
    "CartesianSamples",
    "GuardedArm",
    "LoopStats",
    "LoopTimer",
    "MoveResult",
    "SafeArm",
    "SafetyDecision",
    "SafetyFilter",
    "ServoStream",
    "StateListener",
    "StopLatch",
    "guarded_arm",
    "plan_cartesian",
    "sample_cartesian",
]
