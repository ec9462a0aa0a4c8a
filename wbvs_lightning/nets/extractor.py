"""Feature extractor ``f``: a torchvision trunk (the paper's ResNet18, or a lighter one) and three
MLP layers (the paper's "Implementation")."""

from typing import Literal

import torch
import torchvision
from torch import Tensor, nn

_models = torchvision.models
# name -> (builder, weights enum, width of the pooled trunk output, classifier attribute)
BACKBONES = {
    "resnet18": (_models.resnet18, _models.ResNet18_Weights, 512, "fc"),
    "mobilenet_v3_small": (
        _models.mobilenet_v3_small,
        _models.MobileNet_V3_Small_Weights,
        576,
        "classifier",
    ),
    "mobilenet_v3_large": (
        _models.mobilenet_v3_large,
        _models.MobileNet_V3_Large_Weights,
        960,
        "classifier",
    ),
    "shufflenet_v2_x1_0": (
        _models.shufflenet_v2_x1_0,
        _models.ShuffleNet_V2_X1_0_Weights,
        1024,
        "fc",
    ),
}


class FeatureExtractor(nn.Module):
    """``f: (B, 3, H, W) -> (B, feature_dim)``.

    Args:
        feature_dim: output size (128 in the paper).
        backbone: torchvision trunk (a key of ``BACKBONES``); its classifier is removed.
        weights: ``None`` (random init, the offline default) or ``"imagenet"``, which loads
            torchvision's ImageNet weights through its own download and cache
            (``$TORCH_HOME``); that needs the network or a pre-filled cache.
        hidden_dim: width of the two hidden MLP layers.
        channels_last: run the trunk in the channels-last memory format (faster convolutions
            on CPU for the MobileNets; the weights and the results are the same).
        compile: run the trunk through ``torch.compile`` (inductor; needs a C++ compiler on
            CPU). The compiled graph is built at the first call and is not saved: checkpoints
            hold the plain trunk's weights.
        bn_momentum: momentum of the trunk's BatchNorm running statistics (what validation and
            inference normalise with); ``None`` keeps torchvision's (0.1 for ResNet18, 0.01 for
            the MobileNetV3s, whose statistics then lag training by hundreds of steps: a net
            trained from scratch validates as if constant at first).

    The MLP is Linear-BN-ReLU, Linear-BN-ReLU, Linear: the last layer has no ReLU so that
    features can take any sign. Inputs are in [0, 1] and normalised with ImageNet statistics.
    """

    def __init__(
        self,
        feature_dim: int = 128,
        backbone: str = "resnet18",
        weights: Literal["imagenet"] | None = None,
        hidden_dim: int = 512,
        channels_last: bool = False,
        compile: bool = False,
        bn_momentum: float | None = None,
    ) -> None:
        super().__init__()
        if feature_dim < 1:
            raise ValueError(f"feature_dim={feature_dim!r} must be a positive integer")
        if backbone not in BACKBONES:
            raise ValueError(f"backbone={backbone!r} is unknown; choose one of {sorted(BACKBONES)}")
        if weights not in (None, "imagenet"):
            raise ValueError(f"weights={weights!r} must be null or 'imagenet'")
        if bn_momentum is not None and not 0 < bn_momentum <= 1:
            raise ValueError(f"bn_momentum={bn_momentum!r} must lie in (0, 1] (or be null)")
        build, weight_enum, trunk_dim, classifier = BACKBONES[backbone]
        trunk = build(weights=weight_enum.DEFAULT if weights == "imagenet" else None)
        setattr(trunk, classifier, nn.Identity())
        if bn_momentum is not None:
            for layer in trunk.modules():
                if isinstance(layer, nn.modules.batchnorm._BatchNorm):
                    layer.momentum = bn_momentum
        self.channels_last = channels_last
        self.trunk = trunk.to(memory_format=torch.channels_last) if channels_last else trunk
        self.compile = compile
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
        images = (images - self.mean) / self.std
        if self.channels_last:
            images = images.contiguous(memory_format=torch.channels_last)
        return self.mlp(self._trunk_call()(images))

    def _trunk_call(self) -> nn.Module:
        if not self.compile:
            return self.trunk
        # kept out of the module tree (no second copy in the state dict) and rebuilt for a copy
        compiled = self.__dict__.get("_compiled")
        if compiled is None or compiled._orig_mod is not self.trunk:
            compiled = self.__dict__["_compiled"] = torch.compile(self.trunk)
        return compiled
