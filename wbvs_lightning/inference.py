"""Relative pose inference in the learned feature space (the paper's "Relative Pose Inference").

``p* = argmin_p ||f(I_tar) - h(f(I_src), p)||^2`` over the 7-vector ``p`` of ``T_src_tar``,
restricted to rotations (zero translation) for centred views.
"""

from dataclasses import dataclass

import torch
from torch import Tensor

from .geometry import (
    matrix_to_nearest_rotation,
    matrix_to_quaternion,
    quaternion_canonical,
    random_rotation,
)
from .nets import FeatureTransformer, GroupTransformer


@dataclass(frozen=True)
class InferenceConfig:
    """Descent settings. ``starts``: rotations the descent starts from (identity plus
    ``starts - 1`` fixed random ones); the lowest final energy wins. ``closed_form``: use
    Procrustes for the group transformer (exact; descent is then skipped)."""

    starts: int = 8
    steps: int = 100
    lr: float = 0.05
    closed_form: bool = True

    def __post_init__(self) -> None:
        if self.starts < 1 or self.steps < 0 or self.lr <= 0:
            raise ValueError(f"inference settings {self} need starts >= 1, steps >= 0, lr > 0")


def procrustes(points_src: Tensor, points_tar: Tensor, with_translation: bool) -> Tensor:
    """Closed-form ``argmin ||P_tar - (P_src - t^T) R||`` over SO(3) (and ``t``) for ``(B, K, 3)``
    point sets (Kabsch by SVD, determinant fixed). Returns ``p`` ``(B, 7)``."""
    with torch.autocast(points_src.device.type, enabled=False):  # SVD and det need float32
        points_src, points_tar = points_src.float(), points_tar.float()
        translation = torch.zeros(
            points_src.shape[0], 3, dtype=points_src.dtype, device=points_src.device
        )
        if with_translation:
            mean_src, mean_tar = points_src.mean(1, keepdim=True), points_tar.mean(1, keepdim=True)
            points_src, points_tar = points_src - mean_src, points_tar - mean_tar
        rotation = matrix_to_nearest_rotation(points_src.transpose(1, 2) @ points_tar)
        if with_translation:
            translation = (mean_src - mean_tar @ rotation.transpose(1, 2))[:, 0]
        return torch.cat([translation, matrix_to_quaternion(rotation)], -1)


def start_rotations(starts: int, device: torch.device) -> Tensor:
    """``(starts, 4)`` quaternions: the identity and ``starts - 1`` fixed random rotations."""
    identity = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    others = matrix_to_quaternion(random_rotation(starts - 1, torch.Generator().manual_seed(0)))
    return torch.cat([identity, others])[:starts].to(device)


def feature_energy(
    transformer: FeatureTransformer, f_src: Tensor, f_tar: Tensor, pose: Tensor
) -> Tensor:
    """``(B,)`` energies ``||f_tar - h(f_src, p)||^2``."""
    return (f_tar - transformer(f_src, pose)).pow(2).sum(-1)


def estimate_relative_pose(
    transformer: FeatureTransformer,
    f_src: Tensor,
    f_tar: Tensor,
    rotation_only: bool,
    config: InferenceConfig = InferenceConfig(),
) -> Tensor:
    """``(B, 7)`` estimates of ``p`` from embedded features ``f_src``, ``f_tar`` ``(B, D)``.

    The target feature is fixed (computed once by the caller); the descent runs on all starts at
    once, projecting the quaternion to unit norm (and the translation to zero when
    ``rotation_only``) after every step; its sign is made canonical once, after the descent, so
    that Adam's moments keep matching the parameter they were accumulated for.
    """
    if isinstance(transformer, GroupTransformer) and config.closed_form:
        points = transformer.as_points
        return procrustes(points(f_src), points(f_tar), with_translation=not rotation_only)
    batch, starts = f_src.shape[0], config.starts
    f_src_rep = f_src.detach().repeat_interleave(starts, 0)
    f_tar_rep = f_tar.detach().repeat_interleave(starts, 0)
    quaternion = start_rotations(starts, f_src.device).repeat(batch, 1).requires_grad_(True)
    translation = torch.zeros(
        batch * starts, 3, device=f_src.device, requires_grad=not rotation_only
    )
    parameters = [quaternion] + ([] if rotation_only else [translation])
    optimizer = torch.optim.Adam(parameters, lr=config.lr)
    was_training = transformer.training
    transformer.eval()
    with torch.enable_grad():
        for _ in range(config.steps):
            optimizer.zero_grad()
            pose = torch.cat([translation, quaternion], -1)
            feature_energy(transformer, f_src_rep, f_tar_rep, pose).sum().backward()
            optimizer.step()
            with torch.no_grad():  # back to unit norm; the sign is left to Adam's moments
                quaternion.div_(quaternion.norm(dim=-1, keepdim=True).clamp_min(1e-12))
    with torch.no_grad():
        pose = torch.cat([translation, quaternion_canonical(quaternion)], -1).detach()
        energy = feature_energy(transformer, f_src_rep, f_tar_rep, pose).view(batch, starts)
        best = energy.argmin(1)
    transformer.train(was_training)
    return pose.view(batch, starts, 7)[torch.arange(batch), best]
