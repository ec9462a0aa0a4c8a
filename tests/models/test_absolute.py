"""The absolute-pose baseline: p composed from two absolute estimates, and it learns labels."""

import dataclasses

import torch

from wbvs_lightning.geometry import (
    poses_to_relative,
    quaternion_angle,
    random_rotation,
    rotation_translation_to_transform,
    transform_to_pose7,
)
from wbvs_lightning.models import AbsolutePoseModule
from wbvs_lightning.nets import FeatureExtractor
from wbvs_lightning.recipe import InputRecipe


def test_relative_pose_is_composed_from_the_two_absolute_ones():
    module = AbsolutePoseModule(
        FeatureExtractor(feature_dim=9), recipe=InputRecipe(64, 2, 45.0, False, 0.5, False)
    ).double()
    g = torch.Generator().manual_seed(0)
    T = [
        rotation_translation_to_transform(
            random_rotation(5, g).double(), torch.randn(5, 3, generator=g, dtype=torch.float64)
        )
        for _ in range(2)
    ]
    pose = module.pose_from_features(transform_to_pose7(T[0]), transform_to_pose7(T[1]))
    torch.testing.assert_close(pose, transform_to_pose7(poses_to_relative(*T)), atol=1e-6, rtol=0)
    module.recipe = dataclasses.replace(module.recipe, centering=True)  # rotation only
    centred = module.pose_from_features(transform_to_pose7(T[0]), transform_to_pose7(T[1]))
    assert torch.equal(centred[:, :3], torch.zeros(5, 3, dtype=torch.float64))
    torch.testing.assert_close(centred[:, 3:], pose[:, 3:], atol=1e-9, rtol=0)


def test_it_fits_the_labels_of_a_fixed_batch():
    torch.manual_seed(0)
    module = AbsolutePoseModule(
        FeatureExtractor(feature_dim=12, hidden_dim=32),
        recipe=InputRecipe(32, 2, 45.0, True, 0.5, False),
    )
    module.log_dict = lambda *args, **kwargs: None
    module.check_loss = lambda loss: None
    labels = rotation_translation_to_transform(random_rotation(8), torch.zeros(8, 3))
    batch = {
        "image_src": torch.rand(4, 3, 32, 32),
        "image_tar": torch.rand(4, 3, 32, 32),
        "T_world_view_src": labels[:4],
        "T_world_view_tar": labels[4:],
    }
    truth = transform_to_pose7(poses_to_relative(labels[:4], labels[4:]))

    def pair_error() -> torch.Tensor:  # of p composed from the two estimates, in degrees
        return torch.rad2deg(quaternion_angle(module.predict_pose(batch)[:, 3:], truth[:, 3:]))

    before = pair_error().mean()
    optimizer = torch.optim.Adam(module.parameters(), lr=3e-3)
    losses = []
    for _ in range(80):
        loss = module.training_step(batch, 0)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.3 * losses[0]
    # predict_pose embeds the two images apart, so it is judged with the running statistics,
    # by now those of the fitted batch (0.07-0.18 of `before` over seeds 0-3 on one machine)
    module.eval()
    assert pair_error().mean() < 0.4 * before
