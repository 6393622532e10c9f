"""UR5e kinematics from UR's published DH parameters (pure numpy, used by the twin, control and emulators)."""

from app.kinematics.ur5e import (
    DH_A,
    DH_ALPHA,
    DH_D,
    JOINT_LIMITS_RAD,
    forward,
    forward_all,
    inverse,
    inverse_all,
)

__all__ = [
    "DH_A",
    "DH_ALPHA",
    "DH_D",
    "JOINT_LIMITS_RAD",
    "forward",
    "forward_all",
    "inverse",
    "inverse_all",
]
