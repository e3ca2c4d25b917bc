"""Robot models behind one interface (:class:`RobotModel`)."""

from .base import ModelKernels, RobotModel
from .two_link import PAPER_PHYSICAL, TwoLinkArm

__all__ = ["ModelKernels", "RobotModel", "TwoLinkArm", "PAPER_PHYSICAL"]
