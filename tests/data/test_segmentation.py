import numpy as np
import pytest
import torch

from wbvs_lightning.data import segmentation as segmentation_module
from wbvs_lightning.data.segmentation import (
    SegmentationBank,
    SegmentationDataModule,
    input_size,
    reduce_labels,
    reduce_rgb,
)
from wbvs_lightning.sim.assets import load_objects
from wbvs_lightning.sim.clutter import ClutterConfig

TINY = ClutterConfig(image_size=64, distractors=(1, 2))


def test_input_size_keeps_the_aspect_and_divides_by_8():
    assert input_size(384, 384, 128) == (128, 128)
    assert input_size(480, 640, 128) == (96, 128)
    assert input_size(10, 1000, 128) == (8, 128)


def test_reductions_average_the_image_and_sample_the_labels_at_pixel_centres():
    rgb = np.zeros((1, 6, 6, 3), np.uint8)
    rgb[0, :3, :3] = 90  # one of four 3x3 blocks
    labels = np.zeros((1, 6, 6), np.uint8)
    labels[0, :3, :3] = 4
    # 6 px to 2 x 2 (input_size rounds to the nearest multiple of 8, at least 8: use 48 -> 16)
    big = np.repeat(np.repeat(rgb, 8, 1), 8, 2)  # 48 x 48
    reduced = reduce_rgb(big, 16)
    assert reduced.shape == (1, 16, 16, 3) and reduced.dtype == np.uint8
    assert reduced[0, :8, :8].min() == 90 and reduced[0, 8:, 8:].max() == 0
    small = reduce_labels(np.repeat(np.repeat(labels, 8, 1), 8, 2), 16)
    assert small.shape == (1, 16, 16)
    np.testing.assert_array_equal(small[0, :8, :8], 4)
    assert small[0, 8:].max() == 0 and small[0, :, 8:].max() == 0
    # a mixed block's average lies between its values
    mixed = np.zeros((1, 16, 16, 3), np.uint8)
    mixed[0, :, ::2] = 200
    assert abs(int(reduce_rgb(mixed, 8)[0, 3, 3, 0]) - 100) <= 1


@pytest.fixture(scope="module")
def objects():
    return load_objects(["003_cracker_box", "009_gelatin_box"]), load_objects(["004_sugar_box"])


def test_one_and_two_worker_processes_build_the_same_bank(objects, tmp_path, worker_counts):
    labelled, pool = objects
    processes = worker_counts(segmentation_module, chunk=2, images_per_worker=3)
    one = SegmentationBank(labelled, pool, TINY, 32, 6, seed=4, cache_dir=tmp_path / "one")
    two = SegmentationBank(labelled, pool, TINY, 32, 6, seed=4, cache_dir=tmp_path / "two")
    one.build(workers=1, progress=False)
    two.build(workers=2, progress=False)
    assert processes == [1, 2]
    assert one.path.name == two.path.name  # the key does not depend on the workers
    for name in ("rgb", "labels"):
        np.testing.assert_array_equal(one.arrays[name], two.arrays[name])
    assert one.arrays["rgb"].shape == (6, 32, 32, 3)
    # image i shows labelled object i mod 2
    for index in range(6):
        assert (one.arrays["labels"][index] == index % 2 + 1).any()


def test_the_bank_key_follows_what_sets_the_images(objects, tmp_path):
    labelled, pool = objects
    base = SegmentationBank(labelled, pool, TINY, 32, 6, 4, tmp_path)
    assert base.path == SegmentationBank(labelled, pool, TINY, 32, 6, 4, tmp_path).path
    for other in [
        SegmentationBank(labelled, pool, TINY, 32, 6, 5, tmp_path),
        SegmentationBank(labelled, [], TINY, 32, 6, 4, tmp_path),
        SegmentationBank(labelled, pool, ClutterConfig(image_size=96), 32, 6, 4, tmp_path),
        SegmentationBank(labelled, pool, TINY, 64, 6, 4, tmp_path),
    ]:
        assert other.path != base.path


def test_the_datamodule_splits_by_seed_and_batches_images_with_labels(tmp_path):
    data = SegmentationDataModule(
        objects=["003_cracker_box", "009_gelatin_box"],
        distractors=["004_sugar_box"],
        clutter=TINY,
        image_size=32,
        train_images=4,
        val_images=2,
        batch_size=2,
        bank_workers=1,
        cache_dir=str(tmp_path),
    )
    assert data.bank("train").path != data.bank("val").path
    data.prepare_data()
    data.setup("fit")
    batch = next(iter(data.train_dataloader()))
    assert batch["image"].shape == (2, 3, 32, 32) and batch["image"].max() <= 1
    assert batch["labels"].shape == (2, 32, 32) and int(batch["labels"].max()) <= 2
    with pytest.raises(ValueError, match="multiple of 8"):
        SegmentationDataModule(image_size=30, cache_dir=str(tmp_path))
    with pytest.raises(ValueError, match="train_images=0"):
        SegmentationDataModule(train_images=0, cache_dir=str(tmp_path))


def test_appearance_jitter_changes_the_training_images_only_and_repeats_with_the_seed(tmp_path):
    from wbvs_lightning.data.appearance import AppearanceJitter

    settings = dict(
        objects=["003_cracker_box"],
        distractors=[],
        clutter=TINY,
        image_size=32,
        train_images=3,
        val_images=2,
        bank_workers=1,
        cache_dir=str(tmp_path),
    )
    always = AppearanceJitter(
        tone_probability=1.0,
        gamma_range=(0.5, 0.5),
        gain_range=(1, 1),
        shadow_probability=0,
        blur_probability=0,
        noise_probability=0,
    )
    plain, jittered, again = (
        SegmentationDataModule(**settings, appearance=appearance)
        for appearance in (None, always, always)
    )
    for data in (plain, jittered, again):
        data.setup("fit")
    train = [data._datasets["train"] for data in (plain, jittered, again)]
    rendered, brighter, repeated = (dataset[0]["image"] for dataset in train)
    assert torch.allclose(brighter, rendered.clamp(0, 1) ** 0.5, atol=1e-6)  # the tone curve
    assert torch.equal(brighter, repeated)
    assert torch.equal(train[0][0]["labels"], train[1][0]["labels"])  # labels stay
    val = [data._datasets["val"][0]["image"] for data in (plain, jittered)]
    assert torch.equal(val[0], val[1])
