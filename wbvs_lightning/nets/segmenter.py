"""Semantic segmenters: RGB ``(B, 3, H, W)`` in [0, 1] to class logits ``(B, C, H, W)``
(class 0 the background, ``i + 1`` the ``i``-th object), at the input's resolution."""

import torch
from torch import Tensor, nn
from torch.nn import functional as F

TORCHVISION_SEGMENTERS = ("lraspp_mobilenet_v3_large", "deeplabv3_mobilenet_v3_large")


def _conv(inputs: int, outputs: int, stride: int = 1) -> nn.Sequential:
    """3x3 conv (``stride``) + BatchNorm + ReLU."""
    return nn.Sequential(
        nn.Conv2d(inputs, outputs, 3, stride, padding=1, bias=False),
        nn.BatchNorm2d(outputs),
        nn.ReLU(inplace=True),
    )


class UNet(nn.Module):
    """A light U-Net: a stride-``stem_stride`` stem, an encoder of ``channels`` (each level two
    3x3 conv + BatchNorm + ReLU, halved by max-pooling between levels), a decoder that projects
    the coarser level to the finer one's width (1x1), upsamples it bilinearly, adds the encoder's
    features and refines them (one 3x3 conv), and a 1x1 head whose logits are upsampled to the
    input. The additive skips and the strided stem keep most of the work off the full-resolution
    grid (about 6x faster to train on a CPU than a concatenating U-Net at full resolution). The
    input's sides must divide by ``stem_stride * 2 ** (len(channels) - 1)``.

    With ``refine_channels`` > 0 (and the strided stem) the finest features, upsampled to the
    input, are concatenated with the image itself and refined by one 3x3 conv of that width
    before the head: the outline is drawn at the input's resolution, from its own pixels, not
    by upsampled logits (at 8 channels: a little higher mIoU, no gain on the smallest object;
    ``results/segmentation/README.md``)."""

    def __init__(
        self,
        num_classes: int,
        channels: tuple[int, ...] = (16, 32, 64, 128),
        stem_stride: int = 2,
        refine_channels: int = 0,
    ) -> None:
        super().__init__()
        if stem_stride not in (1, 2):
            raise ValueError(f"stem_stride={stem_stride} must be 1 or 2")
        if refine_channels < 0 or (refine_channels and stem_stride == 1):
            raise ValueError(
                f"refine_channels={refine_channels} must be 0, or > 0 with stem_stride 2 (a "
                "stem of stride 1 already works at the input's resolution)"
            )
        self.encoder = nn.ModuleList()
        previous = 3
        for level, width in enumerate(channels):
            stride = stem_stride if level == 0 else 1
            self.encoder.append(nn.Sequential(_conv(previous, width, stride), _conv(width, width)))
            previous = width
        self.lateral = nn.ModuleList(
            nn.Conv2d(coarse, fine, 1)
            for fine, coarse in zip(channels[:-1], channels[1:], strict=True)
        )
        self.decoder = nn.ModuleList(_conv(width, width) for width in channels[:-1])
        self.refine = _conv(channels[0] + 3, refine_channels) if refine_channels else None
        self.head = nn.Conv2d(refine_channels or channels[0], num_classes, 1)
        self.factor = stem_stride * 2 ** (len(channels) - 1)

    def forward(self, images: Tensor) -> Tensor:
        if images.shape[-1] % self.factor or images.shape[-2] % self.factor:
            raise ValueError(
                f"the U-Net takes images whose sides divide by {self.factor}; got "
                f"{tuple(images.shape[-2:])}"
            )
        skips = []
        x = images
        for level, block in enumerate(self.encoder):
            x = block(F.max_pool2d(x, 2) if level else x)
            skips.append(x)
        for level in reversed(range(len(skips) - 1)):
            up = F.interpolate(
                self.lateral[level](x), size=skips[level].shape[-2:], mode="bilinear"
            )
            x = self.decoder[level](up + skips[level])
        if self.refine is not None:
            x = F.interpolate(x, size=images.shape[-2:], mode="bilinear")
            x = self.refine(torch.cat([x, images], 1))
        logits = self.head(x)
        if logits.shape[-2:] != images.shape[-2:]:
            logits = F.interpolate(logits, size=images.shape[-2:], mode="bilinear")
        return logits


class Segmenter(nn.Module):
    """A segmentation net for ``num_classes`` classes (background included).

    Args:
        num_classes: background plus one per object (the module builds it so).
        arch: ``unet`` (``UNet`` of ``channels``; fast on a CPU) or a torchvision model
            (``lraspp_mobilenet_v3_large``, ``deeplabv3_mobilenet_v3_large``).
        channels: the U-Net's widths per level.
        stem_stride: the U-Net's first convolution's stride (2: its finest level at half the
            input's resolution).
        refine_channels: the U-Net's full-resolution refinement (0: none; ``UNet``).
        channels_last: run in the channels-last memory format (faster convolutions on a CPU:
            1.2-1.6x a training step here; the same function).
        weights_backbone: for a torchvision model, its backbone's pretrained weights (e.g.
            ``IMAGENET1K_V1``; downloaded once, so only where the network reaches the model
            hub); ``None`` trains from scratch.
    """

    def __init__(
        self,
        num_classes: int,
        arch: str = "unet",
        channels: tuple[int, ...] = (16, 32, 64, 128),
        stem_stride: int = 2,
        weights_backbone: str | None = None,
        channels_last: bool = False,
        refine_channels: int = 0,
    ) -> None:
        super().__init__()
        if num_classes < 2:
            raise ValueError(f"num_classes={num_classes} must be >= 2 (background and objects)")
        if arch == "unet":
            if weights_backbone is not None:
                raise ValueError("the U-Net has no pretrained backbone: set weights_backbone: null")
            self.net = UNet(num_classes, tuple(channels), stem_stride, refine_channels)
        elif arch in TORCHVISION_SEGMENTERS:
            from torchvision.models import segmentation

            self.net = getattr(segmentation, arch)(
                weights=None, weights_backbone=weights_backbone, num_classes=num_classes
            )
        else:
            raise ValueError(
                f"arch={arch!r} must be 'unet' or one of {', '.join(TORCHVISION_SEGMENTERS)}"
            )
        self.num_classes = num_classes
        self.arch = arch
        self.channels_last = channels_last
        if channels_last:
            self.net = self.net.to(memory_format=torch.channels_last)

    def forward(self, images: Tensor) -> Tensor:
        if self.channels_last:
            images = images.contiguous(memory_format=torch.channels_last)
        logits = self.net(images)
        logits = logits["out"] if isinstance(logits, dict) else logits
        return logits.contiguous()
