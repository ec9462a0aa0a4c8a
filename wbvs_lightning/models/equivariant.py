"""The paper's self-supervised Siamese model: ``L = L_equi + lambda * L_geo``."""

from collections.abc import Callable

import torch
from torch import Tensor

from ..geometry import quaternion_angle
from ..inference import InferenceConfig, estimate_relative_pose
from ..nets import FeatureExtractor, FeatureTransformer, MLPTransformer
from .base import RelativePoseModule


def pose_magnitude(pose: Tensor, translation_weight: float) -> Tensor:
    """Geodesic size ``||p||`` of ``(B, 7)`` poses: rotation angle (rad) plus weighted ``||t||``."""
    identity = torch.zeros_like(pose[:, 3:])
    identity[:, 0] = 1
    return quaternion_angle(pose[:, 3:], identity) + translation_weight * pose[:, :3].norm(dim=-1)


def equivariance_loss(f_tar: Tensor, transformed: Tensor) -> Tensor:
    """``mean ||f(I_tar) - h(f(I_src), p)||^2``."""
    return (f_tar - transformed).pow(2).sum(-1).mean()


def geodesic_loss(f_src: Tensor, transformed: Tensor, magnitude: Tensor, c: float) -> Tensor:
    """``mean | ||h(f(I_src), p) - f(I_src)|| - c ||p|| |``."""
    return ((transformed - f_src).norm(dim=-1) - c * magnitude).abs().mean()


class EquivariantModule(RelativePoseModule):
    """Siamese ``f`` (shared weights) and ``h`` trained without pose labels beyond ``p``.

    Args:
        extractor: the feature extractor ``f``.
        transformer: a class (or factory) of ``h`` taking ``feature_dim``; built here so that
            ``f`` and ``h`` always agree on the feature size.
        lambda_geo: weight of ``L_geo`` (>= 0; 0 lets the features collapse, as the paper warns).
        geo_scale: the constant ``c`` in ``L_geo``.
        translation_weight: metres-to-radians weight of ``||t||`` in ``||p||``.
        inference: settings of the pose descent used for validation and prediction.
        **kwargs: optimiser, schedule and shared settings of ``RelativePoseModule``.
    """

    def __init__(
        self,
        extractor: FeatureExtractor,
        transformer: Callable[[int], FeatureTransformer] = MLPTransformer,
        lambda_geo: float = 1.0,
        geo_scale: float = 1.0,
        translation_weight: float = 1.0,
        inference: InferenceConfig = InferenceConfig(),
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        if lambda_geo < 0:
            raise ValueError(f"model.lambda_geo={lambda_geo!r} must be >= 0")
        if geo_scale <= 0:
            raise ValueError(
                f"model.geo_scale={geo_scale!r} must be > 0 (the paper's c is non-zero)"
            )
        self.save_hyperparameters(ignore=["extractor", "transformer", "optimizer"])
        self.extractor = extractor
        self.transformer = transformer(extractor.feature_dim)
        self.lambda_geo = lambda_geo
        self.geo_scale = geo_scale
        self.translation_weight = translation_weight
        self.inference = inference

    def features(self, images: Tensor) -> Tensor:
        return self.transformer.embed(self.extractor(images))

    def pair_features(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """``f(I_src), f(I_tar)`` in one pass, so BatchNorm sees both halves."""
        features = self.features(torch.cat([batch["image_src"], batch["image_tar"]]))
        return features.chunk(2)

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        f_src, f_tar = self.pair_features(batch)
        transformed = self.transformer(f_src, batch["pose"])
        equi = equivariance_loss(f_tar, transformed)
        magnitude = pose_magnitude(batch["pose"], self.translation_weight)
        geo = geodesic_loss(f_src, transformed, magnitude, self.geo_scale)
        loss = equi + self.lambda_geo * geo
        self.check_loss(loss)
        self.log_dict(
            {
                "train/loss": loss,
                "train/equi": equi,
                "train/geo": geo,
                "train/feature_std": f_src.detach().std(0).mean(),
            },
            prog_bar=True,
        )
        return loss

    def predict_pose(self, batch: dict[str, Tensor]) -> Tensor:
        with torch.no_grad():
            f_src, f_tar = self.features(batch["image_src"]), self.features(batch["image_tar"])
        return estimate_relative_pose(self.transformer, f_src, f_tar, self.centred, self.inference)
