"""The arm model: description, pressure <-> length calibration, PCC kinematics, IK, workspace.

from armctl.model import load_arm, Arm
"""

from armctl.model.arm import Arm, Forward, arm_from_text, load_arm
from armctl.model.schema import ArmConfig

__all__ = ["Arm", "ArmConfig", "Forward", "arm_from_text", "load_arm"]
