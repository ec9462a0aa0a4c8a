"""Supervised absolute-pose baseline: each image's camera pose in the object frame regressed
from 3-D ground truth (what the paper's method does without); ``p`` follows from two of them."""

from collections.abc import Callable

import torch
from torch import Tensor

from ..geometry import (
    matrix_to_quaternion,
    poses_to_relative,
    quaternion_to_matrix,
    rotation_translation_to_transform,
    transform_to_pose7,
)
from ..nets import AbsolutePoseRegressor, FeatureExtractor
from .base import RegressionModule


class AbsolutePoseModule(RegressionModule):
    """``T_obj_cam = g(f(I))`` for every image, trained on the views' ground truth; ``p`` of a
    pair is ``T_obj_src^-1 T_obj_tar``.

    The label of an image is its frame ``T_world_view`` (the centred virtual camera when
    centred): the training renderer places the object at the world origin, so the world frame
    is the object frame. Loss: squared Frobenius (chordal) rotation error, plus
    ``translation_weight`` times the translation error in metres when the views are not
    centred (a centred view's zoom hides its distance, and its ``p`` has no translation).
    ``features`` gives the 7-vector of ``T_obj_cam``, so the servo caches the target's pose.
    """

    def __init__(
        self,
        extractor: FeatureExtractor,
        regressor: Callable[[int], AbsolutePoseRegressor] = AbsolutePoseRegressor,
        translation_weight: float = 1.0,
        **kwargs,
    ) -> None:
        super().__init__(extractor, regressor, translation_weight, **kwargs)

    def forward(self, images: Tensor) -> tuple[Tensor, Tensor]:
        """``(B, 3, H, W)`` -> ``R_obj_cam (B, 3, 3)``, ``t_obj_cam (B, 3)``."""
        return self.regressor(self.extractor(images))

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        images = torch.cat([batch["image_src"], batch["image_tar"]])
        labels = torch.cat([batch["T_world_view_src"], batch["T_world_view_tar"]])
        rotation, translation = self(images)
        rotation_loss = (rotation - labels[:, :3, :3]).pow(2).sum((-1, -2)).mean()
        translation_loss = (translation - labels[:, :3, 3]).norm(dim=-1).mean()
        loss = rotation_loss
        if not self.centred:
            loss = loss + self.translation_weight * translation_loss
        self.check_loss(loss)
        self.log_dict(
            {
                "train/loss": loss,
                "train/rotation": rotation_loss,
                "train/translation": translation_loss,
            },
            prog_bar=True,
        )
        return loss

    def features(self, images: Tensor) -> Tensor:
        """The 7-vector of each image's ``T_obj_cam`` ``(B, 7)``."""
        rotation, translation = self(images)
        return torch.cat([translation, matrix_to_quaternion(rotation)], dim=-1)

    def pose_from_features(self, pose_src: Tensor, pose_tar: Tensor) -> Tensor:
        """``p`` ``(B, 7)`` of ``T_src_tar = T_obj_src^-1 T_obj_tar`` from two ``features``."""
        T_obj_src, T_obj_tar = (
            rotation_translation_to_transform(quaternion_to_matrix(pose[:, 3:]), pose[:, :3])
            for pose in (pose_src, pose_tar)
        )
        pose = transform_to_pose7(poses_to_relative(T_obj_src, T_obj_tar))
        if self.centred:
            pose = torch.cat([torch.zeros_like(pose[:, :3]), pose[:, 3:]], dim=-1)
        return pose

    def predict_pose(self, batch: dict[str, Tensor]) -> Tensor:
        with torch.no_grad():
            return self.pose_from_features(
                self.features(batch["image_src"]), self.features(batch["image_tar"])
            )
