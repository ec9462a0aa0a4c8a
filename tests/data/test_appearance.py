import pytest
import torch

from wbvs_lightning.data.appearance import AppearanceJitter, jitter_appearance

ONLY = {key: 0.0 for key in ("tone", "shadow", "blur", "noise")}


def only(kind: str, **settings) -> AppearanceJitter:
    return AppearanceJitter(
        **{f"{k}_probability": v for k, v in ONLY.items()} | {f"{kind}_probability": 1.0} | settings
    )


def grey(value: float = 0.5, size: int = 32) -> torch.Tensor:
    return torch.full((3, size, size), value)


def test_each_change_does_what_it_says_and_the_image_stays_in_range():
    generator = torch.Generator().manual_seed(0)
    brighter = jitter_appearance(
        grey(), generator, only("tone", gamma_range=(0.45, 0.45), gain_range=(1, 1))
    )
    assert torch.allclose(brighter, torch.full_like(brighter, 0.5**0.45), atol=1e-6)
    balanced = jitter_appearance(
        grey(), generator, only("tone", gamma_range=(1, 1), gain_range=(1, 1),
                                white_balance_range=(0.8, 1.2)),
    )  # fmt: skip
    channels = balanced.mean(dim=(1, 2))
    assert torch.allclose(balanced, channels[:, None, None].expand_as(balanced), atol=1e-6)
    assert ((channels >= 0.4 - 1e-6) & (channels <= 0.6 + 1e-6)).all()
    assert channels.max() - channels.min() > 1e-3  # each channel its own gain
    shadowed = jitter_appearance(grey(), generator, only("shadow", shadow_range=(0.5, 0.5)))
    assert shadowed.min() < 0.5 * 0.5 + 0.02 and shadowed.max() > 0.48  # one side dark only
    checker = (torch.arange(32)[:, None] + torch.arange(32)[None]) % 2
    pattern = checker.float().expand(3, 32, 32).clone()
    blurred = jitter_appearance(pattern, generator, only("blur"))
    assert blurred.std() < 0.5 * pattern.std()
    assert torch.allclose(blurred.mean(), pattern.mean(), atol=0.02)
    noisy = jitter_appearance(grey(), generator, only("noise", noise_sigma=0.05))
    assert 0 < (noisy - 0.5).std() <= 0.05
    everything = AppearanceJitter(**{f"{k}_probability": 1.0 for k in ONLY})
    for seed in range(5):
        image = torch.rand(3, 24, 24, generator=torch.Generator().manual_seed(seed))
        out = jitter_appearance(image, torch.Generator().manual_seed(seed), everything)
        assert out.shape == image.shape and out.min() >= 0 and out.max() <= 1


def test_draws_repeat_with_the_seed_and_nothing_changes_at_zero_odds():
    image = torch.rand(3, 24, 24, generator=torch.Generator().manual_seed(1))
    config = AppearanceJitter()
    first = jitter_appearance(image, torch.Generator().manual_seed(3), config)
    again = jitter_appearance(image, torch.Generator().manual_seed(3), config)
    assert torch.equal(first, again)
    none = AppearanceJitter(**{f"{k}_probability": 0.0 for k in ONLY})
    assert torch.equal(jitter_appearance(image, torch.Generator(), none), image)


@pytest.mark.parametrize(
    "bad, words",
    [
        ({"tone_probability": 1.5}, "tone_probability=1.5 must lie in [0, 1]"),
        ({"gamma_range": (0.0, 1.0)}, "must be 0 < low <= high"),
        ({"shadow_range": (0.5, 1.5)}, "must be <= 1"),
        ({"white_balance_range": (-0.1, 1.1)}, "white_balance_range=(-0.1, 1.1) must be 0 < low"),
        ({"blur_sigma_px": -1.0}, "blur_sigma_px and noise_sigma >= 0"),
    ],
)
def test_a_bad_setting_says_what_it_must_be(bad, words):
    import re

    with pytest.raises(ValueError, match=re.escape(words)):
        AppearanceJitter(**bad)
