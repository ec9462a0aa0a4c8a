"""Masks from a segmenter: the object's class, off the surface it stands on, stray pieces
dropped, nothing when too little."""

import numpy as np
import pytest
import torch
import yaml
from torch import nn
from torch.nn import functional as F

from wbvs_lightning.masks import MaskPredictor, off_support
from wbvs_lightning.models import SegmentationModule
from wbvs_lightning.runs import RunError, load_segmenter


class FixedLabels(nn.Module):
    """Logits that answer ``labels`` ``(H, W)`` whatever the image."""

    def __init__(self, labels: np.ndarray, classes: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.zeros(1))
        self.logits = 10 * F.one_hot(torch.from_numpy(labels).long(), classes).permute(2, 0, 1)

    def forward(self, images):
        return self.logits[None].float().expand(len(images), -1, -1, -1) + self.weight


def predictor_of(labels: np.ndarray) -> MaskPredictor:
    module = SegmentationModule(
        lambda classes: FixedLabels(labels, classes), ["box", "can"], image_size=64
    )
    return MaskPredictor(module)


def test_the_mask_is_the_objects_class_without_stray_pieces():
    labels = np.zeros((64, 64), np.uint8)
    labels[10:30, 10:30] = 1  # the box
    labels[50:52, 50:52] = 1  # stray box pixels on another object
    labels[40:60, 5:25] = 2  # the can
    predictor = predictor_of(labels)
    image = np.zeros((64, 64, 3), np.uint8)
    box = predictor.mask(image, "box")
    assert box.sum() == 400 and box[10:30, 10:30].all()
    assert predictor.mask(image, "can").sum() == 400
    np.testing.assert_array_equal(predictor.masks(np.stack([image, image]), "box")[1], box)


def test_an_object_cut_in_two_keeps_both_halves_and_too_little_is_nothing():
    labels = np.zeros((64, 64), np.uint8)
    labels[10:30, 10:18] = 1
    labels[10:30, 22:30] = 1  # an occluder passes between
    predictor = predictor_of(labels)
    assert predictor.mask(np.zeros((64, 64, 3), np.uint8), "box").sum() == 320
    speck = np.zeros((64, 64), np.uint8)
    speck[5, 5] = 1
    assert not predictor_of(speck).mask(np.zeros((64, 64, 3), np.uint8), "box").any()


def test_the_logits_are_upsampled_to_the_image():
    labels = np.zeros((64, 64), np.uint8)
    labels[16:48, 16:48] = 2
    mask = predictor_of(labels).mask(np.zeros((128, 128, 3), np.uint8), "can")
    assert mask.shape == (128, 128)
    assert abs(int(mask.sum()) - 64 * 64) <= 4 * 64  # the square at twice the size, +- its edge


def test_an_unknown_object_is_refused_by_name():
    predictor = predictor_of(np.zeros((64, 64), np.uint8))
    with pytest.raises(ValueError, match=r"trained on \['box', 'can'\], not on \['drill'\]"):
        predictor.mask(np.zeros((64, 64, 3), np.uint8), "drill")


def test_a_trained_segmenter_loads_from_its_checkpoint_alone(segmenter_checkpoint):
    module = load_segmenter(segmenter_checkpoint)
    assert module.objects == ["003_cracker_box", "009_gelatin_box"] and module.image_size == 32
    run = segmenter_checkpoint.parent.parent
    metrics = (run / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"val/miou", "val/iou/003_cracker_box", "val/iou/background"} <= set(metrics)
    config = yaml.safe_load((run / "config.yaml").read_text())
    hparams = yaml.safe_load((run / "hparams.yaml").read_text())
    assert hparams["objects"] == config["data"]["objects"]  # linked from the data
    assert hparams["image_size"] == config["data"]["image_size"] == 32
    masks = MaskPredictor(module).masks(np.zeros((2, 384, 384, 3), np.uint8), "009_gelatin_box")
    assert masks.shape == (2, 384, 384) and masks.dtype == bool


def test_a_pose_checkpoint_is_not_a_segmenter_and_back(segmenter_checkpoint, tmp_path):
    from wbvs_lightning.runs import load_run

    with pytest.raises(RunError, match="holds a segmenter, not a pose model"):
        load_run(segmenter_checkpoint)
    foreign = tmp_path / "pose.ckpt"
    torch.save({"hyper_parameters": {"_class_path": "wbvs_lightning.models.RPRModule"}}, foreign)
    with pytest.raises(RunError, match="holds a RPRModule, not a segmenter"):
        load_segmenter(foreign)


def table_scene() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The depth of a tilted table 0.5 m away with a box 4 cm in front of it (rows and columns
    24-40), the box's mask, and a segmenter's mask: the box and a halo of table around it (a
    soft shadow taken for the object), the halo running past the table's far edge (row 4)."""
    u, v = np.meshgrid(np.arange(64) + 0.5, np.arange(64) + 0.5)
    depth = (0.5 / (1 - 0.004 * (v - 32))).astype(np.float32)  # farther up the image
    depth[:4] = 3.0  # the floor, past the table's edge
    box = np.zeros((64, 64), bool)
    box[24:40, 24:40] = True
    depth[box] -= 0.04
    halo = np.zeros_like(box)
    halo[2:46, 18:46] = True
    return depth, box, halo


def within(mask: np.ndarray, pixels: int) -> np.ndarray:
    """The pixels at most ``pixels`` from ``mask`` (a square neighbourhood)."""
    near = np.zeros_like(mask)
    for dy in range(-pixels, pixels + 1):
        for dx in range(-pixels, pixels + 1):
            near |= np.roll(mask, (dy, dx), (0, 1))
    return near


def test_the_pixels_on_or_behind_the_support_surface_are_dropped():
    depth, box, halo = table_scene()
    np.testing.assert_array_equal(off_support(halo, depth, outline_px=0), box)
    np.testing.assert_array_equal(off_support(halo, depth), halo & within(box, 2))  # its rim
    np.testing.assert_array_equal(off_support(halo, np.zeros_like(depth)), halo)  # no depth
    np.testing.assert_array_equal(off_support(np.zeros_like(box), depth), np.zeros_like(box))
    near_table = depth.copy()
    near_table[box] += 0.037  # 3 mm above the table: within the tolerance, dropped
    assert not off_support(halo, near_table, 0.005)[box].any()
    assert off_support(halo, near_table, 0.002)[box].all()


def test_a_mask_mostly_behind_the_plane_is_kept_whole():
    depth, box, halo = table_scene()
    depth[box] += 0.08  # the box now stands 4 cm behind the surface that fills the view
    np.testing.assert_array_equal(off_support(box, depth), box)


def test_a_sliver_of_the_object_is_kept_though_the_object_surrounds_it():
    depth, box, _ = table_scene()
    sliver = np.zeros_like(box)
    sliver[30:33, 28:36] = True  # the rest of the box hidden from the segmenter
    np.testing.assert_array_equal(off_support(sliver, depth), sliver)


def test_the_predictor_drops_the_support_surface_given_depth_and_checks_its_tolerance():
    depth, box, halo = table_scene()
    predictor = predictor_of(halo.astype(np.uint8))
    image = np.zeros((64, 64, 3), np.uint8)
    np.testing.assert_array_equal(predictor.mask(image, "box", depth), within(box, 2))
    np.testing.assert_array_equal(predictor.mask(image, "box"), halo)  # no depth: the image's
    kept = MaskPredictor(predictor.module, support_tolerance_m=None)
    np.testing.assert_array_equal(kept.mask(image, "box", depth), halo)
    with pytest.raises(ValueError, match="support_tolerance_m=0.0 must be positive"):
        MaskPredictor(predictor.module, support_tolerance_m=0.0)
