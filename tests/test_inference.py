import math

import pytest
import torch

from wbvs_lightning.geometry import (
    matrix_to_quaternion,
    quaternion_angle,
    random_rotation,
)
from wbvs_lightning.inference import InferenceConfig, estimate_relative_pose, procrustes
from wbvs_lightning.nets import GroupTransformer


def toy(batch: int, translation: bool, seed: int = 0):
    """Exactly equivariant features: random orthonormal point sets moved by a known p."""
    g = torch.Generator().manual_seed(seed)
    transformer = GroupTransformer(feature_dim=30)
    f_src = transformer.embed(torch.randn(batch, 30, generator=g))
    pose = torch.cat(
        [
            torch.randn(batch, 3, generator=g) * 0.2 * translation,
            matrix_to_quaternion(random_rotation(batch, g)),
        ],
        -1,
    )
    return transformer, f_src, transformer(f_src, pose), pose


@pytest.mark.parametrize("translation", [False, True])
def test_procrustes_recovers_the_pose(translation):
    transformer, f_src, f_tar, pose = toy(16, translation)
    estimate = procrustes(transformer.as_points(f_src), transformer.as_points(f_tar), translation)
    assert quaternion_angle(estimate[:, 3:], pose[:, 3:]).max() < 1e-3
    assert torch.allclose(estimate[:, :3], pose[:, :3], atol=1e-4)


def test_group_features_and_procrustes_work_under_mixed_precision():
    """bf16 autocast (``trainer.precision=bf16-mixed``): QR, SVD and det run in float32."""
    transformer, f_src, f_tar, pose = toy(16, translation=False, seed=2)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        embedded = transformer.embed(f_src.bfloat16())
        estimate = procrustes(transformer.as_points(f_src), transformer.as_points(f_tar), False)
    assert embedded.dtype == torch.float32
    assert quaternion_angle(estimate[:, 3:], pose[:, 3:]).max() < 1e-3


def test_descent_with_restarts_recovers_a_known_rotation():
    transformer, f_src, f_tar, pose = toy(16, translation=False, seed=1)
    config = InferenceConfig(starts=8, steps=300, lr=0.05, closed_form=False)
    estimate = estimate_relative_pose(transformer, f_src, f_tar, rotation_only=True, config=config)
    error = torch.rad2deg(quaternion_angle(estimate[:, 3:], pose[:, 3:]))
    assert error.median() < 1.0
    assert torch.equal(estimate[:, :3], torch.zeros(16, 3))  # projected to the reduced dimension
    # from the identity alone some wide rotations are not reached: restarts matter
    single = estimate_relative_pose(
        transformer, f_src, f_tar, True, InferenceConfig(starts=1, steps=300, closed_form=False)
    )
    single_error = torch.rad2deg(quaternion_angle(single[:, 3:], pose[:, 3:]))
    assert single_error.mean() >= error.mean()


def test_closed_form_is_used_for_the_group_transformer():
    transformer, f_src, f_tar, pose = toy(4, translation=False, seed=2)
    estimate = estimate_relative_pose(transformer, f_src, f_tar, True, InferenceConfig(steps=0))
    assert quaternion_angle(estimate[:, 3:], pose[:, 3:]).max() < 1e-3


def test_bad_inference_settings():
    with pytest.raises(ValueError, match="starts"):
        InferenceConfig(starts=0)
    assert math.isfinite(InferenceConfig().lr)
