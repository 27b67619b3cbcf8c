"""The arm model: description, pressure <-> length calibration, PCC kinematics, IK, workspace.

from armctl.model import load_arm, Arm
"""

from typing import Any

from armctl.model.arm import Arm, Forward, arm_from_text, load_arm


def __getattr__(name: str) -> Any:  # ArmConfig imports pydantic: only when asked for
    if name == "ArmConfig":
        # lazy: pydantic (~0.15 s), only when ArmConfig is asked for
        from armctl.model.schema import ArmConfig

        return ArmConfig
    raise AttributeError(f"module 'armctl.model' has no attribute {name!r}")

__all__ = ["Arm", "ArmConfig", "Forward", "arm_from_text", "load_arm"]
