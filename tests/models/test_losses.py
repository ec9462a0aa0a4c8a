import math
from types import SimpleNamespace

import pytest
import torch

from wbvs_lightning.geometry import (
    poses_to_relative,
    quaternion_angle,
    random_rotation,
    rotation_angle,
    transform_to_pose7,
)
from wbvs_lightning.models import EquivariantModule
from wbvs_lightning.models.equivariant import (
    batch_to_image_pairs,
    equivariance_loss,
    geodesic_loss,
    pose_magnitude,
)
from wbvs_lightning.models.rpr import relative_pose_loss
from wbvs_lightning.nets import FeatureExtractor, GroupTransformer


def test_loss_values_on_hand_made_tensors():
    f_tar = torch.tensor([[1.0, 0.0], [0.0, 2.0]])
    transformed = torch.tensor([[0.0, 0.0], [0.0, 0.0]])
    assert equivariance_loss(f_tar, transformed).item() == pytest.approx((1 + 4) / 2, rel=1e-5)
    f_src = torch.zeros(2, 2)
    moved = torch.tensor([[3.0, 4.0], [0.0, 1.0]])  # distances 5 and 1
    magnitude = torch.tensor([2.0, 1.0])
    assert geodesic_loss(f_src, moved, magnitude, c=1.0).item() == pytest.approx(
        (3 + 0) / 2, rel=1e-5
    )
    assert geodesic_loss(f_src, moved, magnitude, c=0.5).item() == pytest.approx(
        (4 + 0.5) / 2, rel=1e-5
    )


def test_pose_magnitude():
    half = math.sqrt(0.5)
    pose = torch.tensor([[0.0, 0, 1, half, 0, 0, half], [0, 0, 0, 1, 0, 0, 0]])  # 90 deg, 1 m
    assert pose_magnitude(pose, translation_weight=1.0).tolist() == pytest.approx(
        [math.pi / 2 + 1, 0], rel=1e-5, abs=1e-5
    )
    assert pose_magnitude(pose, translation_weight=0.0)[0].item() == pytest.approx(
        math.pi / 2, rel=1e-5
    )


def test_relative_pose_loss_is_sign_invariant():
    q = torch.tensor([[0.0, 0, 0, 1, 0, 0, 0]])
    flipped = torch.tensor([[0.0, 0, 0, -1, 0, 0, 0]])
    rotation, translation = relative_pose_loss(flipped, q, 1.0)
    assert rotation.item() == pytest.approx(0.0, abs=1e-6) and translation.item() == 0
    half = math.sqrt(0.5)
    rotation, _ = relative_pose_loss(torch.tensor([[0.0, 0, 0, half, half, 0, 0]]), q, 1.0)
    assert rotation.item() == pytest.approx(0.5, rel=1e-5)


def test_bad_hyperparameters_name_the_key():
    extractor = FeatureExtractor(feature_dim=6, hidden_dim=8)
    with pytest.raises(ValueError, match="model.lambda_geo"):
        EquivariantModule(extractor, lambda_geo=-1.0)
    with pytest.raises(ValueError, match="model.geo_scale"):
        EquivariantModule(extractor, geo_scale=0.0)
    with pytest.raises(ValueError, match="model.lr_schedule"):
        EquivariantModule(extractor, lr_schedule="linear")


def _batch_of_views(objects: list[int], seed: int = 0) -> dict[str, torch.Tensor]:
    """Pairs of random camera frames of fixed objects, ``p`` as ``views_to_pair`` gives it."""
    generator = torch.Generator().manual_seed(seed)
    count = len(objects)
    views = torch.eye(4, dtype=torch.float64).repeat(2 * count, 1, 1)
    views[:, :3, :3] = random_rotation(2 * count, generator).double()
    views[:, :3, 3] = torch.randn(2 * count, 3, generator=generator, dtype=torch.float64)
    T_src_tar = poses_to_relative(views[:count], views[count:])
    T_src_tar[:, :3, 3] = 0
    return {
        "object_index": torch.tensor(objects),
        "T_world_view_src": views[:count],
        "T_world_view_tar": views[count:],
        "pose": transform_to_pose7(T_src_tar).float(),
        "angle": rotation_angle(T_src_tar[:, :3, :3]).float(),
    }


def test_batch_pairs_are_every_same_object_pair_with_consistent_poses():
    batch = _batch_of_views([0, 1, 0, 0, 1])  # 6 images of object 0, 4 of object 1
    batch["angle"][:] = math.pi  # no angle bound
    pairs = batch_to_image_pairs(batch, centred=True)
    objects = torch.cat([batch["object_index"]] * 2)
    assert len(pairs["src"]) == 6 * 5 + 4 * 3
    assert (objects[pairs["src"]] == objects[pairs["tar"]]).all()
    assert (pairs["src"] != pairs["tar"]).all()
    given = (pairs["src"] == 2) & (pairs["tar"] == 7)  # the batch's own third pair
    assert quaternion_angle(pairs["pose"][given, 3:], batch["pose"][2:3, 3:]).item() < 1e-4
    assert (pairs["pose"][:, :3] == 0).all()

    # the group action makes points fixed to the object (rows Z R_world_view) agree exactly
    views = torch.cat([batch["T_world_view_src"], batch["T_world_view_tar"]]).float()
    object_points = torch.randn(2, 4, 3)
    features = (object_points[objects] @ views[:, :3, :3]).flatten(1)
    transformed = GroupTransformer(12)(features[pairs["src"]], pairs["pose"])
    assert equivariance_loss(features[pairs["tar"]], transformed).item() < 1e-10


def test_batch_pairs_keep_the_batch_angle_bound():
    batch = _batch_of_views([0] * 8, seed=1)
    bound = batch["angle"].max()
    pairs = batch_to_image_pairs(batch, centred=True)
    assert len(pairs["src"]) < 16 * 15
    assert (pairs["angle"] <= bound + 1e-5).all()


def test_batch_pairs_stay_under_one_light_where_pairs_share_lights():
    batch = _batch_of_views([0, 0, 0, 0, 1])
    batch["angle"][:] = math.pi
    batch["light"] = torch.tensor([2, 2, 5, -1, 2])  # -1: each view its own light
    pairs = batch_to_image_pairs(batch, centred=True)
    lights = torch.cat([batch["light"]] * 2)
    src, tar = pairs["src"], pairs["tar"]
    # object 0: 4 images under light 2 (12 pairs), 2 under light 5 (2), 2 pairable with any
    # other of the object's 8 (2 x 7 from them, 6 x 2 to them); object 1: its own pair (2)
    assert len(src) == 12 + 2 + (2 * 7 + 6 * 2) + 2
    assert ((lights[src] == lights[tar]) | (lights[src] < 0) | (lights[tar] < 0)).all()


def _schedule(module: EquivariantModule, total_steps: int) -> list[float]:
    """The rate factor of each step of a fit of ``total_steps`` steps."""
    module._trainer = SimpleNamespace(estimated_stepping_batches=total_steps)
    scheduler = module.configure_optimizers()["lr_scheduler"]["scheduler"]
    return [scheduler.lr_lambdas[0](step) for step in range(total_steps)]


def test_warmup_stable_decay_schedule():
    extractor = FeatureExtractor(feature_dim=6, hidden_dim=8)
    cosine = _schedule(EquivariantModule(extractor, warmup_steps=10), 110)
    assert cosine[9] == pytest.approx(1.0) and cosine[10] == pytest.approx(1.0)
    assert cosine[60] == pytest.approx(0.5, abs=1e-6)  # halfway through the 100 decay steps
    assert all(a >= b for a, b in zip(cosine[10:], cosine[11:], strict=False))
    stable = _schedule(EquivariantModule(extractor, warmup_steps=10, cosine_fraction=0.4), 110)
    assert stable[:10] == pytest.approx(cosine[:10])  # the same warm-up
    assert stable[10:70] == pytest.approx([1.0] * 60)  # constant for the first 60 % after it
    assert stable[90] == pytest.approx(0.5, abs=1e-6)  # then a cosine over the last 40 steps
    assert stable[109] < 0.01
    assert all(s >= c - 1e-9 for s, c in zip(stable, cosine, strict=True))
    with pytest.raises(ValueError, match="model.cosine_fraction"):
        EquivariantModule(extractor, cosine_fraction=0.0)


def test_the_auxiliary_rotation_loss_trains_the_trunk_and_stays_out_of_the_paper_loss():
    torch.manual_seed(0)
    extractor = FeatureExtractor(feature_dim=12, backbone="mobilenet_v3_small", hidden_dim=8)
    plain = EquivariantModule(extractor, GroupTransformer, batch_pairs=True)
    assert not any(key.startswith("aux_regressor") for key in plain.state_dict())
    with pytest.raises(ValueError, match="model.aux_rotation_weight"):
        EquivariantModule(extractor, GroupTransformer, aux_rotation_weight=-1.0)

    module = EquivariantModule(
        extractor, GroupTransformer, batch_pairs=True, aux_rotation_weight=2.0
    )
    logged = {}
    module.log_dict = lambda values, **kwargs: logged.update(values)
    module.log_per_object = lambda *args, **kwargs: None
    module.check_loss = lambda loss: None
    batch = _batch_of_views([0, 1, 0, 1])
    batch["image_src"], batch["image_tar"] = torch.rand(2, 4, 3, 32, 32)
    loss = module.training_step(batch, 0)
    aux = logged["train/aux_rotation"]
    assert 0 < aux.item() <= 1  # 1 - <q, q*>^2
    assert loss.item() == pytest.approx((logged["train/paper_loss"] + 2.0 * aux).item(), rel=1e-5)
    trunk = next(module.extractor.trunk.parameters())
    (gradient,) = torch.autograd.grad(aux, trunk)
    assert gradient.abs().sum() > 0  # the regressor's loss reaches the trunk
