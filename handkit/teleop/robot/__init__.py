"""Project-owned MuJoCo robots for teleop: Baxter / UR5-like arms with Inspire-like hands, and task scenes."""

from handkit.teleop.robot.inspire import HAND_JOINTS, copy_matrix, hand_joint_targets
from handkit.teleop.robot.model import RobotModel, build_robot

__all__ = ["HAND_JOINTS", "RobotModel", "build_robot", "copy_matrix", "hand_joint_targets"]
