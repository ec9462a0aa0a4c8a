"""The paper's self-supervised Siamese model: ``L = L_equi + lambda * L_geo``."""

from collections.abc import Callable

import torch
from torch import Tensor

from ..geometry import poses_to_relative, quaternion_angle, rotation_angle, transform_to_pose7
from ..inference import InferenceConfig, estimate_relative_pose
from ..nets import (
    FeatureExtractor,
    FeatureTransformer,
    GroupTransformer,
    MLPTransformer,
    RelativePoseRegressor,
)
from .base import RelativePoseModule
from .rpr import relative_pose_loss


def pose_magnitude(pose: Tensor, translation_weight: float) -> Tensor:
    """Geodesic size ``||p||`` of ``(B, 7)`` poses: rotation angle (rad) plus weighted ``||t||``."""
    identity = torch.zeros_like(pose[:, 3:])
    identity[:, 0] = 1
    return quaternion_angle(pose[:, 3:], identity) + translation_weight * pose[:, :3].norm(dim=-1)


def batch_to_image_pairs(batch: dict[str, Tensor], centred: bool) -> dict[str, Tensor]:
    """Every ordered pair of distinct images of one object in a batch of ``B`` pairs.

    The batch's ``2B`` images are ``[image_src; image_tar]``; any two of the same object are a
    pair whose ``p`` follows from their image frames ``T_world_view`` (the object is fixed in the
    world), with zero translation when ``centred`` (as in ``views_to_pair``). Pairs whose rotation
    exceeds the largest rotation among the batch's own pairs are dropped, so a baseline
    curriculum still bounds them; so are images lit differently where pairs share a light
    (``batch["light"]``, from ``render.lights``; -1: any two). Returns ``src`` and ``tar``
    ``(N,)`` indices into the images, ``pose`` ``(N, 7)`` of ``T_src_tar`` and ``angle``
    ``(N,)`` (rad); the batch's own pairs are among them.
    """
    objects = torch.cat([batch["object_index"], batch["object_index"]])
    views = torch.cat([batch["T_world_view_src"], batch["T_world_view_tar"]]).double()
    same = (objects[:, None] == objects[None, :]) & ~torch.eye(
        len(objects), dtype=torch.bool, device=objects.device
    )
    if "light" in batch:
        lights = torch.cat([batch["light"], batch["light"]])
        any_light = lights < 0
        same &= (lights[:, None] == lights[None, :]) | any_light[:, None] | any_light[None, :]
    src, tar = same.nonzero(as_tuple=True)
    T_src_tar = poses_to_relative(views[src], views[tar])
    if centred:
        T_src_tar[:, :3, 3] = 0
    angle = rotation_angle(T_src_tar[:, :3, :3])
    keep = angle <= batch["angle"].double().max() + 1e-6
    dtype = batch["pose"].dtype
    return {
        "src": src[keep],
        "tar": tar[keep],
        "pose": transform_to_pose7(T_src_tar[keep]).to(dtype),
        "angle": angle[keep].to(dtype),
    }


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
        batch_pairs: train on every pair of images of one object in the batch
            (``batch_to_image_pairs``: about ``4B^2 / objects`` pairs from the same ``2B``
            images) instead of the batch's ``B`` given pairs. Beyond the paper: the same loss,
            more pairs per forward pass.
        aux_rotation_weight: weight of an auxiliary training loss (beyond the paper; 0: none):
            a small regressor (``RelativePoseRegressor``) must tell each pair's relative
            rotation from its two features, ``1 - <q, q*>^2``, so that the trunk is pushed to
            see what the pair's ``p`` says (e.g. a can's turn about its axis). It is trained
            on the same ``p`` as ``L_equi``, never used at inference, and kept out of
            ``train/paper_loss`` (``L_equi + lambda L_geo``).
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
        batch_pairs: bool = False,
        aux_rotation_weight: float = 0.0,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        if lambda_geo < 0:
            raise ValueError(f"model.lambda_geo={lambda_geo!r} must be >= 0")
        if aux_rotation_weight < 0:
            raise ValueError(f"model.aux_rotation_weight={aux_rotation_weight!r} must be >= 0")
        if geo_scale <= 0:
            raise ValueError(
                f"model.geo_scale={geo_scale!r} must be > 0 (the paper's c is non-zero)"
            )
        self.save_hyperparameters(ignore=["extractor", "transformer", "optimizer"])
        self.save_recipe()
        self.extractor = extractor
        self.transformer = transformer(extractor.feature_dim)
        if (
            isinstance(self.transformer, GroupTransformer)
            and not self.transformer.free_centroid
            and not self.centred
        ):
            raise ValueError(
                "uncentred views (data.pair.centering=false) have a translation in p, which "
                "the group h's orthonormal points cannot follow: set "
                "model.init_args.transformer.init_args.free_centroid=true"
            )
        self.lambda_geo = lambda_geo
        self.geo_scale = geo_scale
        self.translation_weight = translation_weight
        self.inference = inference
        self.batch_pairs = batch_pairs
        self.aux_rotation_weight = aux_rotation_weight
        self.aux_regressor = (
            RelativePoseRegressor(extractor.feature_dim) if aux_rotation_weight > 0 else None
        )

    def features(self, images: Tensor) -> Tensor:
        return self.transformer.embed(self.extractor(images))

    def training_pairs(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``f(I_src), f(I_tar), p`` of the pairs trained on and each pair's object index; the
        ``2B`` images go through ``f`` in one pass, so BatchNorm sees both halves."""
        features = self.features(torch.cat([batch["image_src"], batch["image_tar"]]))
        if not self.batch_pairs:
            return *features.chunk(2), batch["pose"], batch["object_index"]
        pairs = batch_to_image_pairs(batch, self.centred)
        objects = torch.cat([batch["object_index"], batch["object_index"]])[pairs["src"]]
        return features[pairs["src"]], features[pairs["tar"]], pairs["pose"], objects

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        f_src, f_tar, pose, objects = self.training_pairs(batch)
        transformed = self.transformer(f_src, pose)
        equi = equivariance_loss(f_tar, transformed)
        magnitude = pose_magnitude(pose, self.translation_weight)
        geo = geodesic_loss(f_src, transformed, magnitude, self.geo_scale)
        loss = paper_loss = equi + self.lambda_geo * geo
        extra = {}
        if self.aux_regressor is not None:
            aux, _ = relative_pose_loss(self.aux_regressor(f_src, f_tar), pose, 0.0)
            loss = paper_loss + self.aux_rotation_weight * aux
            extra["train/aux_rotation"] = aux
        self.check_loss(loss)
        self.log_dict(
            {
                "train/loss": loss,
                "train/paper_loss": paper_loss,
                "train/equi": equi,
                "train/geo": geo,
                **extra,
                "train/feature_std": f_src.detach().std(0).mean(),
                "train/pairs": float(len(pose)),
            },
            prog_bar=True,
        )
        self.log_per_object("train/equi", (f_tar - transformed).detach().pow(2).sum(-1), objects)
        return loss

    def validation_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        """The pose metrics (from features embedded once), and per object the equivariance
        error of the batch's own pairs against the feature change ``h`` has to explain
        (``||f_tar - f_src||^2``): an object whose features hardly change with the view has the
        latter small and the former no smaller."""
        with torch.no_grad():
            f_src, f_tar = self.features(batch["image_src"]), self.features(batch["image_tar"])
            moved = self.transformer(f_src, batch["pose"])
        self._evaluate(batch, "val", self.pose_from_features(f_src, f_tar))
        objects = batch["object_index"]
        self.log_per_object("val/equi", (f_tar - moved).pow(2).sum(-1), objects)
        self.log_per_object("val/feature_change", (f_tar - f_src).pow(2).sum(-1), objects)

    def predict_pose(self, batch: dict[str, Tensor]) -> Tensor:
        with torch.no_grad():
            f_src, f_tar = self.features(batch["image_src"]), self.features(batch["image_tar"])
        return self.pose_from_features(f_src, f_tar)

    def pose_from_features(self, f_src: Tensor, f_tar: Tensor) -> Tensor:
        """``p`` ``(B, 7)`` from embedded features ``(B, D)`` (a servo loop embeds its fixed
        target image once)."""
        return estimate_relative_pose(self.transformer, f_src, f_tar, self.centred, self.inference)
