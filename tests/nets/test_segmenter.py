import pytest
import torch

from wbvs_lightning.nets import Segmenter, UNet


@pytest.mark.parametrize(
    "arch, refine_channels", [("unet", 0), ("unet", 4), ("lraspp_mobilenet_v3_large", 0)]
)
def test_logits_have_a_class_axis_at_the_input_resolution(arch, refine_channels):
    net = Segmenter(5, arch=arch, channels=(4, 8, 16), refine_channels=refine_channels).eval()
    with torch.no_grad():
        logits = net(torch.rand(2, 3, 64, 96))
    assert logits.shape == (2, 5, 64, 96)


def test_the_unet_is_translation_equivariant_inside_the_image():
    """A fully convolutional net: an image shifted by a multiple of its pooling shifts its
    logits alike, away from the borders."""
    net = UNet(3, (4, 8), stem_stride=1).eval()
    image = torch.zeros(1, 3, 64, 64)
    image[..., 20:30, 20:30] = 1.0
    shifted = torch.roll(image, shifts=(8, 8), dims=(2, 3))
    with torch.no_grad():
        a, b = net(image), net(shifted)
    torch.testing.assert_close(b[..., 24:48, 24:48], a[..., 16:40, 16:40], atol=1e-5, rtol=0)


def test_bad_settings_say_what_to_change():
    with pytest.raises(ValueError, match="arch='vgg'"):
        Segmenter(3, arch="vgg")
    with pytest.raises(ValueError, match="num_classes=1"):
        Segmenter(1)
    with pytest.raises(ValueError, match="no pretrained backbone"):
        Segmenter(3, weights_backbone="IMAGENET1K_V1")
    with pytest.raises(ValueError, match="divide by 8"):
        UNet(3, (4, 8, 16))(torch.rand(1, 3, 28, 32))
    with pytest.raises(ValueError, match="stem_stride=3"):
        UNet(3, stem_stride=3)
    with pytest.raises(ValueError, match="refine_channels=8 must be 0, or > 0 with stem_stride 2"):
        UNet(3, stem_stride=1, refine_channels=8)
