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


def test_descent_recovers_a_known_rotation():
    transformer, f_src, f_tar, pose = toy(16, translation=False, seed=1)
    config = InferenceConfig(starts=8, steps=300, lr=0.05, closed_form=False)
    estimate = estimate_relative_pose(transformer, f_src, f_tar, rotation_only=True, config=config)
    error = torch.rad2deg(quaternion_angle(estimate[:, 3:].double(), pose[:, 3:].double()))
    assert error.median() < 1.0
    assert torch.equal(estimate[:, :3], torch.zeros(16, 3))  # projected to the reduced dimension
    assert (estimate[:, 3] >= 0).all()  # canonical sign, once, after the descent


def test_restarts_escape_the_local_minima_of_an_mlp_energy():
    """The orthonormal group energy, (8/3) sin^2(angle / 2), has no local minima; a random MLP
    ``h`` has them. The best of several starts is never worse than the identity start alone
    (which it includes) and is clearly better on some pairs."""
    from wbvs_lightning.inference import feature_energy
    from wbvs_lightning.nets import MLPTransformer

    torch.manual_seed(0)
    transformer = MLPTransformer(feature_dim=12, hidden_dim=64)
    torch.nn.init.normal_(transformer.net[-1].weight, std=0.5)
    g = torch.Generator().manual_seed(3)
    f_src = torch.randn(32, 12, generator=g)
    pose = torch.cat([torch.zeros(32, 3), matrix_to_quaternion(random_rotation(32, g))], -1)
    with torch.no_grad():
        f_tar = transformer(f_src, pose)

    def energy(starts: int) -> torch.Tensor:
        config = InferenceConfig(starts=starts, steps=200, lr=0.05, closed_form=False)
        estimate = estimate_relative_pose(transformer, f_src, f_tar, True, config)
        with torch.no_grad():
            return feature_energy(transformer, f_src, f_tar, estimate).double()

    single, several = energy(1), energy(8)
    assert (several <= single + 1e-4 * (1 + single)).all()
    assert (several < 0.5 * single).sum() >= 3


def test_closed_form_is_used_for_the_group_transformer():
    transformer, f_src, f_tar, pose = toy(4, translation=False, seed=2)
    estimate = estimate_relative_pose(transformer, f_src, f_tar, True, InferenceConfig(steps=0))
    assert quaternion_angle(estimate[:, 3:], pose[:, 3:]).max() < 1e-3


def test_bad_inference_settings():
    with pytest.raises(ValueError, match="starts"):
        InferenceConfig(starts=0)
    assert math.isfinite(InferenceConfig().lr)
