"""Feature extractor ``f``: a torchvision trunk (the paper's ResNet18, or a lighter one) and three
MLP layers (the paper's "Implementation")."""

from pathlib import Path
from typing import Literal

import torch
import torchvision
from torch import Tensor, nn

from ..files import read_checkpoint

# the classifier attributes of torchvision's classification models, replaced by the identity
CLASSIFIERS = ("fc", "classifier", "heads")


def backbones() -> list[str]:
    """Every trunk ``FeatureExtractor`` can use: torchvision's classification models."""
    return sorted(torchvision.models.list_models(module=torchvision.models))


def build_trunk(backbone: str, imagenet: bool) -> tuple[nn.Module, int]:
    """torchvision's ``backbone`` (random or ImageNet weights) without its classifier, and the
    width of its pooled output (what the classifier's first linear layer took)."""
    if backbone not in backbones():
        raise ValueError(
            f"backbone={backbone!r} is unknown; choose one of torchvision's classification "
            f"models, e.g. mobilenet_v3_small, resnet18 ({len(backbones())} in all)"
        )
    weights = torchvision.models.get_model_weights(backbone).DEFAULT if imagenet else None
    trunk = torchvision.models.get_model(backbone, weights=weights)
    name = next(name for name in CLASSIFIERS if hasattr(trunk, name))
    head = getattr(trunk, name)
    width = next(m for m in [head, *head.modules()] if isinstance(m, nn.Linear)).in_features
    setattr(trunk, name, nn.Identity())
    return trunk, width


def standardize_foreground(images: Tensor, eps: float = 1e-3) -> Tensor:
    """``(B, 3, H, W)`` images with each channel of each image at zero mean and unit variance
    over the image's foreground (pixels with any channel above 0); the background stays 0."""
    foreground = (images > 0).any(1, keepdim=True).to(images.dtype)
    count = foreground.sum((2, 3), keepdim=True).clamp_min(1)
    mean = (images * foreground).sum((2, 3), keepdim=True) / count
    variance = ((images - mean) ** 2 * foreground).sum((2, 3), keepdim=True) / count
    return (images - mean) / (variance + eps**2).sqrt() * foreground


class FeatureExtractor(nn.Module):
    """``f: (B, 3, H, W) -> (B, feature_dim)``.

    Args:
        feature_dim: output size (128 in the paper).
        backbone: a torchvision classification model by name (``backbones()``: resnet18,
            mobilenet_v3_small, ...); its classifier is removed.
        weights: ``None`` (random init, the offline default), ``"imagenet"``, which loads
            torchvision's ImageNet weights through its own download and cache
            (``$TORCH_HOME``; that needs the network or a pre-filled cache), or the path of a
            checkpoint of this project's fits (``best.ckpt``): its extractor's trunk (the
            same ``backbone``) and every MLP layer of the same shape, so that a trunk trained
            self-supervised on the renders (e.g. the group model's) stands in for ImageNet's.
            ``pretrained`` names the submodules so loaded.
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
        input_normalization: ``imagenet`` (ImageNet's channel statistics) or ``per_image``:
            each image's channels standardised over its own foreground (the pixels not zero,
            as a masked background is), so a light's brightness and colour cast are gone
            before the trunk sees the image; the background stays 0.

    The MLP is Linear-BN-ReLU, Linear-BN-ReLU, Linear: the last layer has no ReLU so that
    features can take any sign. Inputs are in [0, 1], normalised as ``input_normalization`` says.
    """

    def __init__(
        self,
        feature_dim: int = 128,
        backbone: str = "resnet18",
        weights: str | None = None,
        hidden_dim: int = 512,
        channels_last: bool = False,
        compile: bool = False,
        bn_momentum: float | None = None,
        input_normalization: Literal["imagenet", "per_image"] = "imagenet",
    ) -> None:
        super().__init__()
        if input_normalization not in ("imagenet", "per_image"):
            raise ValueError(
                f"input_normalization={input_normalization!r} must be 'imagenet' or 'per_image'"
            )
        self.input_normalization = input_normalization
        if feature_dim < 1:
            raise ValueError(f"feature_dim={feature_dim!r} must be a positive integer")
        if weights not in (None, "imagenet") and not Path(weights).is_file():
            raise ValueError(
                f"weights={weights!r} is neither null, 'imagenet' nor a checkpoint file: pass "
                "the best.ckpt of a fit (e.g. the main job's "
                "runs/<name>/version_N/checkpoints/best.ckpt)"
            )
        if bn_momentum is not None and not 0 < bn_momentum <= 1:
            raise ValueError(f"bn_momentum={bn_momentum!r} must lie in (0, 1] (or be null)")
        trunk, trunk_dim = build_trunk(backbone, weights == "imagenet")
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
        self.pretrained: list[str] = ["trunk"] if weights == "imagenet" else []
        if weights not in (None, "imagenet"):
            self.pretrained = self.load_fit_weights(Path(weights), backbone)

    def load_fit_weights(self, checkpoint: Path, backbone: str) -> list[str]:
        """Load a fit's extractor weights (``weights``); the names of the submodules loaded."""
        state = read_checkpoint(checkpoint).get("state_dict", {})
        prefixes = sorted({key[: key.index("trunk.")] for key in state if "trunk." in key}, key=len)
        if not prefixes:
            raise ValueError(f"weights={str(checkpoint)!r} holds no feature extractor's trunk")
        saved = {k[len(prefixes[0]) :]: v for k, v in state.items() if k.startswith(prefixes[0])}
        trunk = {k.removeprefix("trunk."): v for k, v in saved.items() if k.startswith("trunk.")}
        try:
            self.trunk.load_state_dict(trunk)
        except RuntimeError as error:
            raise ValueError(
                f"weights={str(checkpoint)!r} holds another trunk than backbone={backbone!r}: "
                "set the backbone that checkpoint was trained with"
            ) from error
        loaded = ["trunk"]
        for index, layer in enumerate(self.mlp):
            own = layer.state_dict()
            layer_state = {key: saved.get(f"mlp.{index}.{key}") for key in own}
            if own and all(
                value is not None and value.shape == own[key].shape
                for key, value in layer_state.items()
            ):
                layer.load_state_dict(layer_state)
                loaded.append(f"mlp.{index}")
        return loaded

    def hold_pretrained(self, held: bool) -> None:
        """Hold the ``pretrained`` submodules fixed (no gradients, BatchNorm statistics frozen)
        or release them to train with the rest."""
        for name in self.pretrained:
            module = self.get_submodule(name)
            module.requires_grad_(not held)
            module.train(self.training and not held)

    def forward(self, images: Tensor) -> Tensor:
        if self.input_normalization == "per_image":
            images = standardize_foreground(images)
        else:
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
