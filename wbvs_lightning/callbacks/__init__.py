"""Callbacks used during ``fit``."""

from .curriculum import BaselineCurriculum
from .servo_eval import ServoEvalCallback

__all__ = ["BaselineCurriculum", "ServoEvalCallback"]
