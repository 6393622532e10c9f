"""Control: the safety gate, jerk-limited Cartesian motion and loop timing (only the device contracts).

- :mod:`app.control.safety`: ``SafetyFilter`` (workspace box, height floor, step limits) and ``SafeArm``,
  the one gate every motion command passes.
- :mod:`app.control.motion`: ``CartesianMotion.move_to`` (blocking), ``ServoStream`` (streamed targets),
  ``plan_cartesian`` / ``sample_cartesian`` (pure trajectories, no arm).
- :mod:`app.control.loop`: ``LoopTimer`` (cycles, overruns, period error, watchdog).
"""

from app.control.loop import LoopStats, LoopTimer
from app.control.motion import (
    CartesianMotion,
    CartesianSamples,
    MoveResult,
    ServoStream,
    plan_cartesian,
    sample_cartesian,
)
from app.control.safety import SafeArm, SafetyDecision, SafetyFilter

__all__ = [
    "CartesianMotion",
    "CartesianSamples",
    "LoopStats",
    "LoopTimer",
    "MoveResult",
    "SafeArm",
    "SafetyDecision",
    "SafetyFilter",
    "ServoStream",
    "plan_cartesian",
    "sample_cartesian",
]
