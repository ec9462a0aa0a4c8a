import math

import pytest
import torch

from wbvs_lightning.models import EquivariantModule
from wbvs_lightning.models.equivariant import equivariance_loss, geodesic_loss, pose_magnitude
from wbvs_lightning.models.rpr import relative_pose_loss
from wbvs_lightning.nets import FeatureExtractor


def test_loss_values_on_hand_made_tensors():
    f_tar = torch.tensor([[1.0, 0.0], [0.0, 2.0]])
    transformed = torch.tensor([[0.0, 0.0], [0.0, 0.0]])
    assert equivariance_loss(f_tar, transformed).item() == pytest.approx((1 + 4) / 2)
    f_src = torch.zeros(2, 2)
    moved = torch.tensor([[3.0, 4.0], [0.0, 1.0]])  # distances 5 and 1
    magnitude = torch.tensor([2.0, 1.0])
    assert geodesic_loss(f_src, moved, magnitude, c=1.0).item() == pytest.approx((3 + 0) / 2)
    assert geodesic_loss(f_src, moved, magnitude, c=0.5).item() == pytest.approx((4 + 0.5) / 2)


def test_pose_magnitude():
    half = math.sqrt(0.5)
    pose = torch.tensor([[0.0, 0, 1, half, 0, 0, half], [0, 0, 0, 1, 0, 0, 0]])  # 90 deg, 1 m
    assert pose_magnitude(pose, translation_weight=1.0).tolist() == pytest.approx(
        [math.pi / 2 + 1, 0]
    )
    assert pose_magnitude(pose, translation_weight=0.0)[0].item() == pytest.approx(math.pi / 2)


def test_relative_pose_loss_is_sign_invariant():
    q = torch.tensor([[0.0, 0, 0, 1, 0, 0, 0]])
    flipped = torch.tensor([[0.0, 0, 0, -1, 0, 0, 0]])
    rotation, translation = relative_pose_loss(flipped, q, 1.0)
    assert rotation.item() == pytest.approx(0.0) and translation.item() == 0
    half = math.sqrt(0.5)
    rotation, _ = relative_pose_loss(torch.tensor([[0.0, 0, 0, half, half, 0, 0]]), q, 1.0)
    assert rotation.item() == pytest.approx(0.5)


def test_bad_hyperparameters_name_the_key():
    extractor = FeatureExtractor(feature_dim=6, hidden_dim=8)
    with pytest.raises(ValueError, match="model.lambda_geo"):
        EquivariantModule(extractor, lambda_geo=-1.0)
    with pytest.raises(ValueError, match="model.geo_scale"):
        EquivariantModule(extractor, geo_scale=0.0)
    with pytest.raises(ValueError, match="model.lr_schedule"):
        EquivariantModule(extractor, lr_schedule="linear")
