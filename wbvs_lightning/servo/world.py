"""The camera seam: where the servo loop takes its images from. The loop moves the arm (joints,
IK, back-off) and asks its world for what the wrist camera sees there; SAPIEN's
``sim.robot.PandaScene`` is one world, and any other renderer, or a real arm with a camera,
is another that answers the same four members."""

from typing import Protocol, runtime_checkable

import numpy as np

from ..perturbations import Perturbation
from ..recipe import View
from ..sim.robot import RobotSceneConfig


@runtime_checkable
class World(Protocol):
    """A scene with one object on the table and the Panda's wrist camera.

    ``config``: the camera (``image_size``, ``K``, ``fov_deg``) and the object's place;
    ``T_world_object``: ``(4, 4)`` float, the object's pose in the robot base (= world)
    frame, the frame of ``View.T_world_cam``."""

    config: RobotSceneConfig
    T_world_object: np.ndarray

    def stage(self, perturbation: Perturbation | None) -> None:
        """Set the scene up for an episode (its distractors, occluder, light, noise)."""

    def render(self, q: np.ndarray, step: int | None = None, image_size: int | None = None) -> View:
        """The wrist camera's view with the arm at joints ``q`` ``(7,)`` rad: RGB, the object's
        mask, depth along the optical axis and the OpenCV camera pose. ``step`` ``None``: the
        target image (the scene's own light); ``k``: current image ``k`` (0 the start), under
        the staged perturbation. ``image_size``: px of this image (``None``: the camera's)."""
