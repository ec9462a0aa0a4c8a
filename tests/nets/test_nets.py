import copy
import math
import re
from pathlib import Path

import pytest
import torch
import torchvision

from wbvs_lightning.geometry import (
    matrix_to_quaternion,
    pose7_to_transform,
    random_rotation,
    transform_to_pose7,
)
from wbvs_lightning.inference import procrustes
from wbvs_lightning.nets import (
    FeatureExtractor,
    GroupTransformer,
    MLPTransformer,
    RelativePoseRegressor,
    backbones,
)
from wbvs_lightning.nets.extractor import standardize_foreground
from wbvs_lightning.nets.transformer import polar_factor


def random_poses(n: int, seed: int, translation: float = 0.0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    rotation = matrix_to_quaternion(random_rotation(n, g))
    return torch.cat([translation * torch.randn(n, 3, generator=g), rotation], -1)


def test_extractor_shapes_and_errors():
    extractor = FeatureExtractor(feature_dim=16, hidden_dim=32).eval()
    assert extractor(torch.rand(3, 3, 32, 32)).shape == (3, 16)
    with pytest.raises(ValueError, match="feature_dim"):
        FeatureExtractor(feature_dim=0)
    with pytest.raises(ValueError, match="backbone='vgg'"):
        FeatureExtractor(backbone="vgg")


# the trunks the sweeps use, and one of each other head kind (a classifier Sequential, a ViT)
TRUNKS = ["resnet18", "mobilenet_v3_small", "mobilenet_v3_large", "shufflenet_v2_x1_0"]
TRUNKS += ["efficientnet_b0", "regnet_y_400mf"]


def test_the_backbones_are_torchvisions_registry():
    assert set(TRUNKS) <= set(backbones())
    widths = {"resnet18": 512, "mobilenet_v3_small": 576, "shufflenet_v2_x1_0": 1024}
    for name, width in widths.items():
        assert FeatureExtractor(feature_dim=9, backbone=name).mlp[0].in_features == width


@pytest.mark.parametrize("backbone", TRUNKS)
def test_every_backbone_gives_features_and_channels_last_changes_nothing(backbone):
    torch.manual_seed(0)
    plain = FeatureExtractor(feature_dim=9, backbone=backbone).eval()
    fast = FeatureExtractor(feature_dim=9, backbone=backbone, channels_last=True).eval()
    fast.load_state_dict(plain.state_dict())
    images = torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(fast(images), plain(images), atol=1e-4, rtol=1e-4)
    assert plain(images).shape == (2, 9)


def test_bn_momentum_sets_every_trunk_batchnorm():
    def momenta(extractor: FeatureExtractor) -> set[float]:
        layers = extractor.trunk.modules()
        return {m.momentum for m in layers if isinstance(m, torch.nn.BatchNorm2d)}

    assert momenta(FeatureExtractor(backbone="mobilenet_v3_small")) == {0.01}  # torchvision's
    assert momenta(FeatureExtractor(backbone="mobilenet_v3_small", bn_momentum=0.1)) == {0.1}
    with pytest.raises(ValueError, match="bn_momentum=0"):
        FeatureExtractor(bn_momentum=0)


def test_compiled_trunk_is_kept_out_of_the_state_dict():
    plain, compiled = FeatureExtractor(feature_dim=9), FeatureExtractor(feature_dim=9, compile=True)
    assert compiled.state_dict().keys() == plain.state_dict().keys()
    call = compiled._trunk_call()  # torch.compile is lazy: nothing is compiled here
    assert call is not compiled.trunk and call._orig_mod is compiled.trunk
    copied = copy.deepcopy(compiled)
    assert copied._trunk_call()._orig_mod is copied.trunk  # a copy compiles its own trunk
    assert plain._trunk_call() is plain.trunk


def test_imagenet_weights_go_through_torchvision_loading(monkeypatch):
    """The option uses torchvision's own weight loading; here it is fed offline."""
    calls = []
    reference = torchvision.models.resnet18().state_dict()

    def offline_state_dict(self, *args, **kwargs):
        calls.append(self)
        return reference

    monkeypatch.setattr(torchvision.models.WeightsEnum, "get_state_dict", offline_state_dict)
    extractor = FeatureExtractor(weights="imagenet")
    assert calls == [torchvision.models.ResNet18_Weights.IMAGENET1K_V1]
    assert torch.equal(extractor.trunk.conv1.weight, reference["conv1.weight"])


def test_per_image_normalization_removes_each_images_brightness_and_colour_cast():
    generator = torch.Generator().manual_seed(0)
    images = torch.rand(3, 3, 16, 16, generator=generator) * 0.8 + 0.1
    images[:, :, :4] = 0  # a masked background
    standard = standardize_foreground(images)
    foreground = standard[:, :, 4:]
    assert torch.allclose(foreground.mean((2, 3)), torch.zeros(3, 3), atol=1e-5)
    assert torch.allclose(foreground.std((2, 3), unbiased=False), torch.ones(3, 3), atol=1e-3)
    assert (standard[:, :, :4] == 0).all()
    # another light: each channel scaled and offset on the object alone
    gain, offset = torch.tensor([0.5, 1.4, 0.9]).view(1, 3, 1, 1), 0.05
    relit = images.clone()
    relit[:, :, 4:] = images[:, :, 4:] * gain + offset
    assert torch.allclose(standardize_foreground(relit), standard, atol=1e-3)
    extractor = FeatureExtractor(feature_dim=6, hidden_dim=8, input_normalization="per_image")
    extractor.eval()
    assert torch.allclose(extractor(relit), extractor(images), atol=1e-3)
    with pytest.raises(ValueError, match="input_normalization"):
        FeatureExtractor(input_normalization="batch")


def test_mlp_transformer_is_residual():
    h = MLPTransformer(feature_dim=8, hidden_dim=16)
    f, p = torch.randn(5, 8), random_poses(5, 0)
    assert torch.equal(h(f, p), f)  # zero-initialised last layer
    torch.nn.init.normal_(h.net[-1].weight)
    residual = h.net(torch.cat([f, p], -1))
    assert residual.abs().max() > 0.1
    torch.testing.assert_close(h(f, p), f + residual, atol=1e-5, rtol=1e-5)


def test_mlp_transformer_can_read_features_as_a_group_models_orthonormal_points():
    raw = torch.randn(5, 12, generator=torch.Generator().manual_seed(0))
    assert torch.equal(MLPTransformer(12).embed(raw), raw)  # the paper's: as it is
    points = MLPTransformer(12, embedding="points").embed(raw)
    assert torch.equal(points, GroupTransformer(12).embed(raw))
    frames = points.view(5, 4, 3)
    torch.testing.assert_close(
        frames.transpose(1, 2) @ frames, torch.eye(3).expand(5, 3, 3) / 3, atol=1e-5, rtol=0
    )
    with pytest.raises(ValueError, match="multiple of 3"):
        MLPTransformer(10, embedding="points")
    with pytest.raises(ValueError, match="'plain' or 'points'"):
        MLPTransformer(9, embedding="qr")


def test_identity_pose_is_learnable():
    torch.manual_seed(0)
    h = MLPTransformer(feature_dim=8, hidden_dim=32)
    torch.nn.init.normal_(h.net[-1].weight, std=0.5)
    identity = torch.tensor([0, 0, 0, 1.0, 0, 0, 0]).expand(64, 7)
    f = torch.randn(64, 8)
    optimizer = torch.optim.Adam(h.parameters(), lr=1e-2)
    first = None
    for _ in range(200):
        loss = (h(f, identity) - f).pow(2).sum(-1).mean()
        first = first if first is not None else loss.item()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert first > 0.1 and loss.item() < 1e-3 * first


@pytest.mark.parametrize("orthonormalization", ["qr", "polar"])
def test_group_transformer_is_an_action_with_orthonormal_frames(orthonormalization):
    h = GroupTransformer(feature_dim=12, orthonormalization=orthonormalization)
    f = h.embed(torch.randn(6, 12))
    points = h.as_points(f)
    gram = points.transpose(1, 2) @ points
    assert torch.allclose(gram, torch.eye(3).expand(6, 3, 3) / 3, atol=1e-5)
    p1, p2 = random_poses(6, 1, 0.3), random_poses(6, 2, 0.3)
    composed = transform_to_pose7(pose7_to_transform(p1) @ pose7_to_transform(p2))
    assert torch.allclose(h(h(f, p1), p2), h(f, composed), atol=1e-5)
    identity = torch.tensor([0, 0, 0, 1.0, 0, 0, 0]).expand(6, 7)
    assert torch.allclose(h(f, identity), f, atol=1e-6)
    # the geodesic relation holds by construction for rotations
    rotation_only = torch.cat([torch.zeros(6, 3), p1[:, 3:]], -1)
    angle = 2 * torch.acos(rotation_only[:, 3].clamp(max=1))
    distance = (h(f, rotation_only) - f).norm(dim=-1)
    assert torch.allclose(distance, math.sqrt(8 / 3) * torch.sin(angle / 2), atol=1e-5)
    with pytest.raises(ValueError, match="multiple of 3"):
        GroupTransformer(feature_dim=128)
    with pytest.raises(ValueError, match="'qr' or 'polar'"):
        GroupTransformer(feature_dim=12, orthonormalization="svd")


def test_polar_frames_are_the_nearest_orthonormal_ones_and_commute_with_rotations():
    g = torch.Generator().manual_seed(0)
    # columns stretched unevenly, as an extractor's raw output would be
    raw = torch.randn(8, 14, 3, generator=g, dtype=torch.float64) * torch.tensor([1.0, 0.3, 0.05])
    u, _, vh = torch.linalg.svd(raw, full_matrices=False)
    torch.testing.assert_close(polar_factor(raw), u @ vh, atol=1e-9, rtol=0)
    rotation = random_rotation(8, g).double()
    h = GroupTransformer(feature_dim=42, orthonormalization="polar")
    rotated = h.embed((raw @ rotation).flatten(1).float())
    expected = (h.as_points(h.embed(raw.flatten(1).float())) @ rotation.float()).flatten(1)
    torch.testing.assert_close(rotated, expected, atol=1e-5, rtol=0)
    qr = GroupTransformer(feature_dim=42)  # Gram-Schmidt does not commute with rotations
    qr_expected = (qr.as_points(qr.embed(raw.flatten(1).float())) @ rotation.float()).flatten(1)
    assert (qr.embed((raw @ rotation).flatten(1).float()) - qr_expected).abs().max() > 0.1
    # finite gradients where the singular values coincide (an orthonormal input)
    orthonormal = u.clone().requires_grad_()
    polar_factor(orthonormal).pow(3).sum().backward()
    assert orthonormal.grad.isfinite().all()


def test_group_transformer_with_free_centroid_translates_only_the_centroid():
    h = GroupTransformer(feature_dim=12, free_centroid=True)
    f = h.embed(torch.randn(6, 12) + 5.0)
    points = h.as_points(f)
    centroid = points.mean(1, keepdim=True)
    shape = points - centroid
    gram = shape.transpose(1, 2) @ shape
    assert torch.allclose(gram, torch.eye(3).expand(6, 3, 3) / 3, atol=1e-5)
    assert centroid.norm(dim=-1).min() > 1.0  # left free, not normalised away
    pose = random_poses(6, 3, 0.3)
    moved = h.as_points(h.embed(h(f, pose)))  # re-embedding an image of the action changes nothing
    assert torch.allclose(moved, h.as_points(h(f, pose)), atol=1e-4)
    recovered = procrustes(points, h.as_points(h(f, pose)), with_translation=True)
    assert torch.allclose(pose7_to_transform(recovered), pose7_to_transform(pose), atol=1e-4)


def test_rpr_outputs_a_canonical_unit_quaternion():
    regressor = RelativePoseRegressor(feature_dim=8)
    out = regressor(torch.randn(4, 8), torch.randn(4, 8))
    assert out.shape == (4, 7)
    assert torch.allclose(out[:, 3:].norm(dim=-1), torch.ones(4), atol=1e-5)
    assert (out[:, 3] >= 0).all()


def save_fit_checkpoint(path, extractor: FeatureExtractor, prefix: str = "extractor.") -> str:
    """A checkpoint file as a fit writes it, holding ``extractor``'s weights under ``prefix``."""
    state = {prefix + key: value for key, value in extractor.state_dict().items()}
    torch.save({"state_dict": state, "hyper_parameters": {}}, path)
    return str(path)


def fitted_extractor(feature_dim: int = 9) -> FeatureExtractor:
    torch.manual_seed(0)
    extractor = FeatureExtractor(feature_dim, backbone="mobilenet_v3_small", hidden_dim=16)
    with torch.no_grad():  # statistics unlike a fresh net's, so that buffers are seen loaded
        for layer in extractor.modules():
            if isinstance(layer, torch.nn.modules.batchnorm._BatchNorm):
                layer.running_mean.uniform_(-1, 1)
    return extractor


def test_extractor_starts_from_a_fits_checkpoint(tmp_path):
    fitted = fitted_extractor()
    path = save_fit_checkpoint(tmp_path / "fit.ckpt", fitted)
    same = FeatureExtractor(9, backbone="mobilenet_v3_small", hidden_dim=16, weights=path)
    assert same.pretrained == ["trunk", "mlp.0", "mlp.1", "mlp.3", "mlp.4", "mlp.6"]
    for key, value in fitted.state_dict().items():
        assert torch.equal(same.state_dict()[key], value), key
    # another feature size: every layer but the last, which starts fresh
    wider = FeatureExtractor(12, backbone="mobilenet_v3_small", hidden_dim=16, weights=path)
    assert wider.pretrained == ["trunk", "mlp.0", "mlp.1", "mlp.3", "mlp.4"]
    assert torch.equal(wider.mlp[4].running_mean, fitted.mlp[4].running_mean)
    # an extractor nested deeper in its module; another MLP width: the trunk alone
    nested = save_fit_checkpoint(tmp_path / "nested.ckpt", fitted, prefix="module.extractor.")
    trunk = FeatureExtractor(9, backbone="mobilenet_v3_small", weights=nested)
    assert trunk.pretrained == ["trunk"]
    assert torch.equal(trunk.trunk.features[0][0].weight, fitted.trunk.features[0][0].weight)


@pytest.mark.parametrize(
    "weights, message",
    [
        ("nowhere.ckpt", "neither null, 'imagenet' nor a checkpoint file"),
        ("empty", "holds no feature extractor's trunk"),
        ("fit", "another trunk than backbone='resnet18'"),
        ("truncated", "is not a readable checkpoint"),
    ],
)
def test_extractor_weights_that_cannot_be_used_say_why(tmp_path, weights, message):
    if weights == "empty":
        weights = str(tmp_path / "empty.ckpt")
        torch.save({"state_dict": {"transformer.w": torch.zeros(1)}}, weights)
    elif weights == "fit":
        weights = save_fit_checkpoint(tmp_path / "fit.ckpt", fitted_extractor())
    elif weights == "truncated":  # a copy that stopped halfway
        whole = Path(save_fit_checkpoint(tmp_path / "fit.ckpt", fitted_extractor())).read_bytes()
        weights = str(tmp_path / "truncated.ckpt")
        Path(weights).write_bytes(whole[: len(whole) // 2])
    with pytest.raises(ValueError, match=re.escape(message)):
        FeatureExtractor(9, backbone="resnet18", weights=weights)


def test_held_pretrained_weights_get_no_gradient_and_keep_their_statistics(tmp_path):
    path = save_fit_checkpoint(tmp_path / "fit.ckpt", fitted_extractor())
    extractor = FeatureExtractor(12, backbone="mobilenet_v3_small", hidden_dim=16, weights=path)
    extractor.train().hold_pretrained(True)
    statistics = extractor.mlp[1].running_mean.clone()
    extractor(torch.rand(4, 3, 32, 32)).pow(2).sum().backward()
    assert all(p.grad is None for p in extractor.trunk.parameters())
    assert extractor.mlp[0].weight.grad is None and not extractor.mlp[1].training
    assert torch.equal(extractor.mlp[1].running_mean, statistics)
    assert extractor.mlp[6].weight.grad.abs().sum() > 0  # the new last layer learns
    extractor.hold_pretrained(False)
    assert extractor.mlp[1].training and all(p.requires_grad for p in extractor.parameters())
    extractor(torch.rand(4, 3, 32, 32)).pow(2).sum().backward()
    assert next(extractor.trunk.parameters()).grad.abs().sum() > 0
