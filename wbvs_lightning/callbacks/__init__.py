"""Callbacks used during ``fit``."""

from .curriculum import BaselineCurriculum

__all__ = ["BaselineCurriculum"]
