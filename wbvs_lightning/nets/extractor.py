"""Feature extractor ``f``: a ResNet18 trunk and three MLP layers (the paper's "Implementation")."""

from typing import Literal

import torch
import torchvision
from torch import Tensor, nn

BACKBONES = {"resnet18": (torchvision.models.resnet18, torchvision.models.ResNet18_Weights, 512)}


class FeatureExtractor(nn.Module):
    """``f: (B, 3, H, W) -> (B, feature_dim)``.

    Args:
        feature_dim: output size (128 in the paper).
        backbone: torchvision trunk; its classifier is removed.
        weights: ``None`` (random init, the offline default) or ``"imagenet"``, which loads
            torchvision's ImageNet weights through its own download and cache
            (``$TORCH_HOME``); that needs the network or a pre-filled cache.
        hidden_dim: width of the two hidden MLP layers.

    The MLP is Linear-BN-ReLU, Linear-BN-ReLU, Linear: the last layer has no ReLU so that
    features can take any sign. Inputs are in [0, 1] and normalised with ImageNet statistics.
    """

    def __init__(
        self,
        feature_dim: int = 128,
        backbone: str = "resnet18",
        weights: Literal["imagenet"] | None = None,
        hidden_dim: int = 512,
    ) -> None:
        super().__init__()
        if feature_dim < 1:
            raise ValueError(f"feature_dim={feature_dim!r} must be a positive integer")
        if backbone not in BACKBONES:
            raise ValueError(f"backbone={backbone!r} is unknown; choose one of {sorted(BACKBONES)}")
        if weights not in (None, "imagenet"):
            raise ValueError(f"weights={weights!r} must be null or 'imagenet'")
        build, weight_enum, trunk_dim = BACKBONES[backbone]
        trunk = build(weights=weight_enum.DEFAULT if weights == "imagenet" else None)
        trunk.fc = nn.Identity()
        self.trunk = trunk
        self.feature_dim = feature_dim
        self.mlp = nn.Sequential(
            nn.Linear(trunk_dim, hidden_dim),
            nn.BatchNorm1d(hidden_dim),
            nn.ReLU(inplace=True),
            nn.Linear(hidden_dim, hidden_dim),
            nn.BatchNorm1d(hidden_dim),
            nn.ReLU(inplace=True),
            nn.Linear(hidden_dim, feature_dim),
        )
        self.register_buffer("mean", torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1))

    def forward(self, images: Tensor) -> Tensor:
        return self.mlp(self.trunk((images - self.mean) / self.std))
