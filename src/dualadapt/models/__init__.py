"""Robot models behind one interface (:class:`RobotModel`)."""

from .base import ModelKernels, RobotModel, register_robot, robot_builder, robot_kinds
from .two_link import PAPER_PHYSICAL, TwoLinkArm
from .vendor_gravity import VendorGravity

__all__ = ["ModelKernels", "RobotModel", "TwoLinkArm", "VendorGravity", "PAPER_PHYSICAL", "register_robot",
           "robot_kinds", "robot_builder"]
