"""Feature transformers ``h(f, p)``: how a feature moves when the camera moves by ``p``.

``p`` is the ``(B, 7)`` vector ``[tx, ty, tz, qw, qx, qy, qz]`` of ``T_src_tar``
(docs/conventions.md).
Each transformer also owns ``embed``, the map from the extractor's raw output to the space it
acts on (identity for the MLP, orthonormal K x 3 frames for the group action).
"""

from typing import Literal

import torch
from torch import Tensor, nn

from ..geometry import quaternion_to_matrix


class FeatureTransformer(nn.Module):
    """Interface: ``embed(raw) -> f`` and ``forward(f, p) -> h(f, p)``, all ``(B, feature_dim)``."""

    feature_dim: int

    def embed(self, raw: Tensor) -> Tensor:
        return raw


class MLPTransformer(FeatureTransformer):
    """The paper's ``h``: a 2-layer MLP on ``[f, p]`` (ReLU after the first layer) whose output
    is a residual added to ``f``. The last layer starts at zero, so ``h(f, p) = f`` at init.

    ``embedding``: ``plain`` (the paper's: ``f`` is the extractor's output as it is) or
    ``points``: that output read as K 3-D points with orthonormal columns, as
    ``GroupTransformer`` embeds it (QR), so that an extractor started from a group model's fit
    keeps the features it learnt there. Features can still collapse (the same frame for every
    view): ``L_geo`` is what prevents it, as in the paper.
    """

    def __init__(
        self,
        feature_dim: int,
        hidden_dim: int = 256,
        pose_dim: int = 7,
        embedding: Literal["plain", "points"] = "plain",
    ) -> None:
        super().__init__()
        if feature_dim < 1:
            raise ValueError(f"feature_dim={feature_dim!r} must be a positive integer")
        if embedding not in ("plain", "points"):
            raise ValueError(f"embedding={embedding!r} must be 'plain' or 'points'")
        if embedding == "points" and feature_dim % 3:
            raise ValueError(
                f"embedding='points' reads f as K 3-D points: feature_dim={feature_dim} must be "
                "a multiple of 3 (126: the main job's 42 points)"
            )
        self.feature_dim = feature_dim
        self.points = GroupTransformer(feature_dim) if embedding == "points" else None
        self.net = nn.Sequential(
            nn.Linear(feature_dim + pose_dim, hidden_dim),
            nn.ReLU(inplace=True),
            nn.Linear(hidden_dim, feature_dim),
        )
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)

    def embed(self, raw: Tensor) -> Tensor:
        return raw if self.points is None else self.points.embed(raw)

    def forward(self, features: Tensor, pose: Tensor) -> Tensor:
        return features + self.net(torch.cat([features, pose], dim=-1))


class GroupTransformer(FeatureTransformer):
    """``h`` as an exact action of SE(3): ``f`` is K 3-D points (a K x 3 matrix ``F``, rows are
    points in the source camera frame) and ``h(F, p) = (F - t^T) R`` with ``(R, t) = T_src_tar``,
    i.e. each point is re-expressed in the target camera frame. Equivariance holds by
    construction and inference is closed-form (``inference.procrustes``).

    ``embed`` orthonormalises the three K-dim columns and scales them so ``F^T F = I / 3`` and
    ``||F|| = 1``: without it the features collapse to rank 1. ``orthonormalization`` picks how:
    ``qr`` (Gram-Schmidt, the prototype's) or ``polar`` (the nearest orthonormal frame,
    ``polar_factor``), which commutes with rotations, ``embed(raw R) = embed(raw) R``, so the
    extractor only has to be equivariant up to a symmetric stretch of the frame. Under the
    constraint ``||h(F, p) - F|| = sqrt(8/3) sin(angle / 2)`` for every ``F``, so the paper's
    geodesic loss is constant: the constraint replaces it.

    Orthonormal columns cannot be translated (``F - t^T`` is no longer orthonormal), so for
    uncentred views, where ``p`` has a translation, set ``free_centroid``: the points' centroid
    is then left free (it learns a point fixed to the object, in camera coordinates) and only
    the centred points are orthonormalised, so a translation moves the centroid alone.
    """

    def __init__(
        self,
        feature_dim: int,
        orthonormalize: bool = True,
        free_centroid: bool = False,
        orthonormalization: Literal["qr", "polar"] = "qr",
    ) -> None:
        super().__init__()
        if feature_dim < 3 or feature_dim % 3:
            raise ValueError(
                f"feature_dim={feature_dim!r} must be a positive multiple of 3 (group transformer)"
            )
        if orthonormalization not in ("qr", "polar"):
            raise ValueError(f"orthonormalization={orthonormalization!r} must be 'qr' or 'polar'")
        self.feature_dim = feature_dim
        self.points = feature_dim // 3
        self.orthonormalize = orthonormalize
        self.orthonormalization = orthonormalization
        self.free_centroid = free_centroid

    def as_points(self, features: Tensor) -> Tensor:
        return features.reshape(features.shape[0], self.points, 3)

    def embed(self, raw: Tensor) -> Tensor:
        points = self.as_points(raw.float())  # QR needs float32 under mixed precision
        centroid = points.mean(1, keepdim=True) if self.free_centroid else 0.0
        points = points - centroid
        if self.orthonormalize and self.orthonormalization == "polar":
            points = polar_factor(points) / 3**0.5
        elif self.orthonormalize:
            q, r = torch.linalg.qr(points)
            # fix QR's sign ambiguity so the frame varies smoothly with the input
            signs = torch.sign(torch.diagonal(r, dim1=-2, dim2=-1))
            points = q * torch.where(signs == 0, 1.0, signs)[:, None, :] / 3**0.5
        else:
            points = points / points.flatten(1).norm(dim=-1).clamp_min(1e-8)[:, None, None]
        return (points + centroid).flatten(1)

    def forward(self, features: Tensor, pose: Tensor) -> Tensor:
        rotation = quaternion_to_matrix(pose[:, 3:])
        points = self.as_points(features) - pose[:, None, :3]
        return (points @ rotation).flatten(1)


def polar_factor(matrices: Tensor, iterations: int = 16) -> Tensor:
    """The orthonormal factor ``U V^T`` of ``(B, K, 3)`` matrices ``U S V^T`` (their nearest
    matrices with orthonormal columns) by Newton-Schulz iterations, whose gradients stay finite
    where singular values coincide (unlike SVD's). Every iteration commutes with rotations,
    ``polar_factor(A R) = polar_factor(A) R``, converged or not. Singular values below about
    ``1.5 ** -iterations`` of the largest are not lifted to 1 (a rank-deficient input)."""
    # sum of squared singular values 2.9 < 3: every one below sqrt(3), where the iteration converges
    x = matrices * (2.9**0.5 / matrices.flatten(1).norm(dim=-1).clamp_min(1e-12))[:, None, None]
    identity = torch.eye(matrices.shape[-1], dtype=matrices.dtype, device=matrices.device)
    for _ in range(iterations):
        x = x @ (1.5 * identity - 0.5 * x.transpose(-1, -2) @ x)
    return x
