"""Appearance randomisation of training images, for cameras unlike the renderer: another tone
curve, exposure and white balance, soft cast shadows, lens blur and sensor noise, drawn afresh
each time an image is read (the rendered bank stays as it is). SAPIEN's rasteriser writes its
linear colour as it is, with hard shadows only where a light casts them; a camera, or a path
tracer such as the Mitsuba world, encodes sRGB (a brighter tone curve), blurs and lets shadows
fall softly."""

import math
from dataclasses import dataclass

import torch
from torch import Tensor
from torch.nn import functional as F


@dataclass(frozen=True)
class AppearanceJitter:
    """Each change is applied with its ``*_probability``: a tone curve ``x ** gamma`` with
    ``gamma`` drawn log-uniform in ``gamma_range`` (1 / 2.2 is about sRGB's encoding of a linear
    image), an exposure gain from ``gain_range`` and a white balance, each channel's own gain
    drawn from ``white_balance_range`` (``(1, 1)``: none, and nothing drawn); a soft shadow, a
    random half-plane darkened to ``shadow_range`` of its brightness behind an edge
    ``shadow_softness`` of the image's side wide; a Gaussian blur of ``blur_sigma_px`` (upper
    end drawn uniform); Gaussian noise of ``noise_sigma`` (upper end drawn uniform, in [0, 1]
    units)."""

    tone_probability: float = 0.7
    gamma_range: tuple[float, float] = (0.4, 1.1)
    gain_range: tuple[float, float] = (0.75, 1.3)
    white_balance_range: tuple[float, float] = (1.0, 1.0)
    shadow_probability: float = 0.4
    shadow_range: tuple[float, float] = (0.35, 0.85)
    shadow_softness: float = 0.08
    blur_probability: float = 0.4
    blur_sigma_px: float = 1.2
    noise_probability: float = 0.4
    noise_sigma: float = 0.03

    def __post_init__(self) -> None:
        for key in ("tone", "shadow", "blur", "noise"):
            value = getattr(self, f"{key}_probability")
            if not 0 <= value <= 1:
                raise ValueError(f"appearance.{key}_probability={value} must lie in [0, 1]")
        for key in ("gamma_range", "gain_range", "white_balance_range", "shadow_range"):
            low, high = getattr(self, key)
            if not 0 < low <= high:
                raise ValueError(f"appearance.{key}={getattr(self, key)} must be 0 < low <= high")
        if self.shadow_range[1] > 1:
            raise ValueError(f"appearance.shadow_range={self.shadow_range} must be <= 1 (darker)")
        if self.shadow_softness <= 0 or self.blur_sigma_px < 0 or self.noise_sigma < 0:
            raise ValueError(
                "appearance.shadow_softness must be > 0, blur_sigma_px and noise_sigma >= 0"
            )


def _uniform(generator: torch.Generator, low: float, high: float) -> float:
    return low + (high - low) * float(torch.rand((), generator=generator))


def _gaussian_blur(image: Tensor, sigma: float) -> Tensor:
    """``image`` ``(3, H, W)`` blurred by a separable Gaussian of ``sigma`` px (edges
    replicated)."""
    radius = max(1, math.ceil(3 * sigma))
    offsets = torch.arange(-radius, radius + 1, dtype=image.dtype)
    kernel = torch.exp(-0.5 * (offsets / sigma) ** 2)
    kernel = kernel / kernel.sum()
    padded = F.pad(image[None], (radius, radius, radius, radius), mode="replicate")
    rows = F.conv2d(padded, kernel.view(1, 1, 1, -1).expand(3, 1, 1, -1), groups=3)
    return F.conv2d(rows, kernel.view(1, 1, -1, 1).expand(3, 1, -1, 1), groups=3)[0]


def _soft_shadow(image: Tensor, generator: torch.Generator, config: AppearanceJitter) -> Tensor:
    """``image`` with a random half-plane darkened behind a soft edge."""
    height, width = image.shape[1:]
    angle = _uniform(generator, 0.0, 2 * math.pi)
    normal = torch.tensor([math.cos(angle), math.sin(angle)], dtype=image.dtype)
    ys, xs = torch.meshgrid(
        torch.linspace(-0.5, 0.5, height, dtype=image.dtype),
        torch.linspace(-0.5, 0.5, width, dtype=image.dtype),
        indexing="ij",
    )
    offset = _uniform(generator, -0.4, 0.4)
    distance = xs * normal[0] + ys * normal[1] - offset
    inside = torch.sigmoid(distance / (config.shadow_softness / 4))
    darkness = _uniform(generator, *config.shadow_range)
    return image * (1 - inside * (1 - darkness))


def jitter_appearance(
    image: Tensor, generator: torch.Generator, config: AppearanceJitter
) -> Tensor:
    """A float RGB ``image`` ``(3, H, W)`` in [0, 1] with ``config``'s changes drawn from
    ``generator``; the result stays in [0, 1]."""

    def draw(probability: float) -> bool:
        return float(torch.rand((), generator=generator)) < probability

    if draw(config.tone_probability):
        low, high = (math.log(value) for value in config.gamma_range)
        gamma = math.exp(_uniform(generator, low, high))
        gain = _uniform(generator, *config.gain_range)
        image = (image.clamp(0, 1) ** gamma) * gain
        low, high = config.white_balance_range
        if (low, high) != (1.0, 1.0):
            channel_gains = low + (high - low) * torch.rand(3, generator=generator)
            image = image * channel_gains.to(image.dtype)[:, None, None]
    if draw(config.shadow_probability):
        image = _soft_shadow(image, generator, config)
    if draw(config.blur_probability) and config.blur_sigma_px > 0:
        sigma = _uniform(generator, 0.3, max(config.blur_sigma_px, 0.3))
        image = _gaussian_blur(image, sigma)
    if draw(config.noise_probability) and config.noise_sigma > 0:
        sigma = _uniform(generator, 0.0, config.noise_sigma)
        image = image + sigma * torch.randn(image.shape, generator=generator, dtype=image.dtype)
    return image.clamp(0, 1)
