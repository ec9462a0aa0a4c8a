"""RPR baseline: direct relative pose regression with the same backbone (supervised by ``p``)."""

from collections.abc import Callable

import torch
from torch import Tensor

from ..nets import FeatureExtractor, RelativePoseRegressor
from .base import RegressionModule


def relative_pose_loss(
    estimate: Tensor, target: Tensor, translation_weight: float
) -> tuple[Tensor, Tensor]:
    """Rotation loss ``1 - <q, q*>^2`` (sign-invariant, smooth); translation loss ``||t - t*||``."""
    rotation = (1 - (estimate[:, 3:] * target[:, 3:]).sum(-1).pow(2)).mean()
    translation = translation_weight * (estimate[:, :3] - target[:, :3]).norm(dim=-1).mean()
    return rotation, translation


class RPRModule(RegressionModule):
    """``p = g([f(I_src), f(I_tar)])`` with a shared extractor ``f`` and a regressor ``g``;
    ``**kwargs`` go to ``RelativePoseModule`` (optimiser, schedule, shared settings)."""

    def __init__(
        self,
        extractor: FeatureExtractor,
        regressor: Callable[[int], RelativePoseRegressor] = RelativePoseRegressor,
        translation_weight: float = 1.0,
        **kwargs,
    ) -> None:
        super().__init__(extractor, regressor, translation_weight, **kwargs)

    def forward(self, image_src: Tensor, image_tar: Tensor) -> Tensor:
        features = self.extractor(torch.cat([image_src, image_tar]))
        estimate = self.regressor(*features.chunk(2))
        if self.centred:
            estimate = torch.cat([torch.zeros_like(estimate[:, :3]), estimate[:, 3:]], -1)
        return estimate

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        estimate = self(batch["image_src"], batch["image_tar"])
        rotation, translation = relative_pose_loss(estimate, batch["pose"], self.translation_weight)
        loss = rotation + translation
        self.check_loss(loss)
        self.log_dict(
            {"train/loss": loss, "train/rotation": rotation, "train/translation": translation},
            prog_bar=True,
        )
        return loss

    def predict_pose(self, batch: dict[str, Tensor]) -> Tensor:
        return self(batch["image_src"], batch["image_tar"])
