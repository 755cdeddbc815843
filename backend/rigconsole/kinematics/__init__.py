"""DH forward and inverse kinematics of the 5-joint arm."""

from rigconsole.kinematics.arm import (
    ArmKinematics,
    IKError,
    JointLimitError,
    UnreachableError,
)

__all__ = ["ArmKinematics", "IKError", "JointLimitError", "UnreachableError"]
