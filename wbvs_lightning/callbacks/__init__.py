"""Callbacks used during ``fit``."""

from .curriculum import BaselineCurriculum
from .sampling import HardObjectSampling
from .servo_eval import ServoEvalCallback

__all__ = ["BaselineCurriculum", "HardObjectSampling", "ServoEvalCallback"]
