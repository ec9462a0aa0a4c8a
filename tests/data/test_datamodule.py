import pickle

import numpy as np
import pytest
import torch

from wbvs_lightning.data import PairConfig, PairDataModule, ViewBank
from wbvs_lightning.data import sources as sources_module
from wbvs_lightning.data.appearance import AppearanceJitter
from wbvs_lightning.data.pairs import anchor_indices
from wbvs_lightning.recipe import RenderConfig
from wbvs_lightning.sim.assets import AssetError

OBJECTS = ["003_cracker_box", "009_gelatin_box"]
TINY = RenderConfig(image_size=32)


def datamodule(tmp_path, **overrides) -> PairDataModule:
    arguments = dict(
        objects=OBJECTS,
        render=TINY,
        train_pairs=6,
        val_pairs=4,
        test_pairs=4,
        views_per_object=5,
        eval_views_per_object=4,
        batch_size=2,
        cache_dir=str(tmp_path / "cache"),
    )
    return PairDataModule(**{**arguments, **overrides})


@pytest.mark.parametrize("mode", ["online", "bank"])
def test_same_seed_same_pairs_and_splits_differ(tmp_path, mode):
    first = datamodule(tmp_path, mode=mode).dataset("train")
    second = datamodule(tmp_path, mode=mode).dataset("train")
    for index in (0, 3, 11):  # 11 lies past len: a later epoch's pair
        a, b = first[index], second[index]
        assert torch.equal(a["image_src"], b["image_src"]) and torch.equal(a["pose"], b["pose"])
    other = datamodule(tmp_path, mode=mode, seed=1).dataset("train")[0]
    assert not torch.equal(other["image_src"], first[0]["image_src"])
    val = datamodule(tmp_path, mode=mode).dataset("val")[0]
    assert not torch.equal(val["image_src"], first[0]["image_src"])


def test_training_epochs_draw_new_pairs_and_validation_repeats(tmp_path):
    dm = datamodule(tmp_path)
    train, val = dm.train_dataloader().sampler, dm.val_dataloader().sampler
    epoch0 = list(train)
    train.set_epoch(1)
    assert set(epoch0).isdisjoint(train) and sorted(epoch0) == list(range(6))
    val_epoch0 = list(val)
    val.set_epoch(1)
    assert list(val) == val_epoch0


def test_bank_is_reused_and_invalidated(tmp_path, monkeypatch):
    dm = datamodule(tmp_path, mode="bank")
    dm.prepare_data()
    bank = dm.dataset("train").source
    assert bank.is_complete and bank.arrays[0]["rgb"].shape == (5, 64, 64, 3)  # render_size

    def no_render(*args, **kwargs):
        raise AssertionError("a complete bank was rendered again")

    monkeypatch.setattr(sources_module.ObjectRenderer, "sample_view", no_render)
    again = datamodule(tmp_path, mode="bank").dataset("train")
    assert again.source.path == bank.path
    assert torch.equal(again[0]["image_src"], dm.dataset("train")[0]["image_src"])
    # any change that alters the images gives another bank, which must be rendered
    changed = datamodule(tmp_path, mode="bank", render=RenderConfig(image_size=32, fov_deg=50))
    with pytest.raises(AssertionError, match="rendered again"):
        changed.dataset("train")
    assert not datamodule(tmp_path, mode="bank", views_per_object=6).source("train").is_complete


def test_interrupted_bank_build_is_never_taken_as_complete(tmp_path, monkeypatch, assets):
    calls = {"n": 0}
    original = sources_module.ObjectRenderer.sample_view

    def flaky(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)

    monkeypatch.setattr(sources_module.ObjectRenderer, "sample_view", flaky)
    bank = ViewBank(assets[:1], TINY, 4, seed=0, cache_dir=tmp_path)
    with pytest.raises(KeyboardInterrupt):
        bank.build(progress=False)
    assert not bank.is_complete and not bank.path.exists()
    assert not list(tmp_path.glob("*.partial-*"))
    with pytest.raises(RuntimeError, match="not built"):
        bank.arrays  # noqa: B018
    monkeypatch.setattr(sources_module.ObjectRenderer, "sample_view", original)
    assert bank.build(progress=False).is_complete


def test_one_and_two_worker_processes_build_the_same_bank(tmp_path, worker_counts, assets):
    processes = worker_counts(sources_module, chunk=3, images_per_worker=4)
    render = RenderConfig(image_size=32, lights=2)
    one = ViewBank(assets[:2], render, 7, seed=3, cache_dir=tmp_path / "one")
    two = ViewBank(assets[:2], render, 7, seed=3, cache_dir=tmp_path / "two")
    one.build(workers=1, progress=False)
    two.build(workers=2, progress=False)
    assert processes == [1, 2]
    assert one.path.name == two.path.name  # the key does not depend on the workers
    for ours, theirs in zip(one.arrays, two.arrays, strict=True):
        assert ours["rgb"].shape == (7, render.render_size, render.render_size, 3)
        for name in ("rgb", "mask", "depth", "T_world_cam"):
            np.testing.assert_array_equal(ours[name], theirs[name])
    # view i is a function of (seed, object, i): a smaller bank holds the first views
    fewer = ViewBank(assets[:2], render, 4, seed=3, cache_dir=tmp_path / "one").build(
        progress=False
    )
    for ours, theirs in zip(one.arrays, fewer.arrays, strict=True):
        np.testing.assert_array_equal(ours["rgb"][:4], theirs["rgb"])
        assert not np.array_equal(ours["rgb"][0], ours["rgb"][1])


def test_a_second_builder_waits_for_the_first_and_a_dead_ones_leftovers_go(assets, tmp_path):
    import fcntl
    import threading

    bank = ViewBank(assets[:1], TINY, 4, seed=0, cache_dir=tmp_path)
    dead = tmp_path / f"{bank.path.name}.partial-999999"  # a builder killed mid-build
    (dead / "003_cracker_box").mkdir(parents=True)
    lock_path = tmp_path / f"{bank.path.name}.lock"
    with open(lock_path, "a+") as held:  # a live builder holds the lock
        fcntl.flock(held, fcntl.LOCK_EX)
        held.write("12345")
        held.flush()
        builder = threading.Thread(target=bank.build, kwargs={"progress": False})
        builder.start()
        builder.join(timeout=1.5)
        assert builder.is_alive() and not bank.is_complete  # it waits, deleting nothing
        assert dead.exists()
    builder.join(timeout=60)
    assert bank.is_complete and not dead.exists()
    assert lock_path.read_text() != "12345"  # it names its own pid while it holds the lock
    second = ViewBank(assets[:1], TINY, 4, seed=0, cache_dir=tmp_path).build(progress=False)
    assert second.path == bank.path and not list(tmp_path.glob("*.partial-*"))


def test_bank_pairs_are_distinct_views_in_range(tmp_path):
    dm = datamodule(
        tmp_path,
        mode="bank",
        views_per_object=12,
        pair=PairConfig(centering=False, min_angle_deg=20, max_angle_deg=180),
    )
    dataset = dm.dataset("train")
    for index in range(6):
        pair = dataset[index]
        assert not torch.equal(pair["T_world_cam_src"], pair["T_world_cam_tar"])


def test_anchored_training_pairs_start_at_anchors_and_evaluation_pairs_do_not(tmp_path):
    plain = datamodule(tmp_path, mode="bank", views_per_object=12, precompute_views=True)
    anchored = datamodule(
        tmp_path,
        mode="bank",
        views_per_object=12,
        precompute_views=True,
        anchor_share=1.0,
        anchor_views=2,
    )
    bank = anchored.dataset("train").source
    starts = set()
    for index in range(12):
        pair = anchored.dataset("train")[index]
        poses = bank.arrays[int(pair["object_index"])]["T_world_cam"]
        anchors = poses[anchor_indices(poses, 2)]
        assert (anchors == pair["T_world_cam_src"].numpy()).all((1, 2)).any()
        starts.add(pair["T_world_cam_src"].numpy().tobytes())
    assert len(starts) > 2  # two anchors of each of two objects
    for split in ("val", "test"):
        for index in range(4):
            a, b = plain.dataset(split)[index], anchored.dataset(split)[index]
            assert torch.equal(a["image_src"], b["image_src"]) and torch.equal(a["pose"], b["pose"])
    half = datamodule(tmp_path, mode="bank", views_per_object=12, anchor_share=0.5)
    drawn = [half.dataset("train")[index]["T_world_cam_src"] for index in range(40)]
    plain_drawn = [plain.dataset("train")[index]["T_world_cam_src"] for index in range(40)]
    assert sum(not torch.equal(a, b) for a, b in zip(drawn, plain_drawn, strict=True)) > 5
    with pytest.raises(ValueError, match="data.anchor_share"):
        datamodule(tmp_path, anchor_share=1.5)
    with pytest.raises(ValueError, match="data.mode=bank or folder"):
        datamodule(tmp_path, mode="online", anchor_share=0.5)
    with pytest.raises(ValueError, match="data.anchor_views"):
        datamodule(tmp_path, mode="bank", anchor_share=0.5, anchor_views=0)


def test_pairs_share_a_light_when_the_bank_has_lights(tmp_path):
    render = RenderConfig(image_size=32, lights=3)
    dm = datamodule(
        tmp_path, mode="bank", render=render, views_per_object=12, precompute_views=True
    )
    dataset = dm.dataset("train")
    bank = dataset.source
    poses = [array["T_world_cam"] for array in bank.arrays]
    for index in range(12):
        pair = dataset[index]
        views = poses[int(pair["object_index"])]
        src, tar = (
            int(np.flatnonzero((views == pair[f"T_world_cam_{end}"].numpy()).all((1, 2)))[0])
            for end in ("src", "tar")
        )
        assert src != tar and src % 3 == tar % 3 == int(pair["light"])
    # the views of one light are lit alike, those of two lights are not (same pose not needed:
    # the mean brightness of an object's views moves with its light)
    brightness = [bank.arrays[0]["rgb"][i][bank.arrays[0]["mask"][i]].mean() for i in range(12)]
    per_light = [np.mean(brightness[light::3]) for light in range(3)]
    assert max(per_light) - min(per_light) > 3
    assert datamodule(tmp_path, mode="bank").dataset("train")[0]["light"] == -1
    online = datamodule(tmp_path, mode="online", render=render).dataset("train")
    online_lights = {int(online[index]["light"]) for index in range(3)}
    assert len(online_lights) == 3 and min(online_lights) >= 0  # a light of each pair's own
    with pytest.raises(ValueError, match="at least 2 per light"):
        datamodule(tmp_path, mode="bank", render=render, views_per_object=5).dataset("train")
    # the key is stable across sessions (a changed key orphans every cached bank)
    assert ViewBank(bank.objects, TINY, 5, 0, tmp_path).key == "84a1ad405460a34c"
    assert ViewBank(bank.objects, RenderConfig(image_size=32, lights=2), 5, 0, tmp_path).key != (
        ViewBank(bank.objects, TINY, 5, 0, tmp_path).key
    )


@pytest.mark.parametrize("centering", [True, False])
def test_precomputed_views_give_the_same_pairs(tmp_path, centering):
    pair = PairConfig(centering=centering, object_size=0.6, mask_background=True)
    plain = datamodule(tmp_path, mode="bank", views_per_object=9, pair=pair).dataset("train")
    precomputed = datamodule(
        tmp_path, mode="bank", views_per_object=9, pair=pair, precompute_views=True
    ).dataset("train")
    for index in (0, 5, 17):
        a, b = plain[index], precomputed[index]
        assert a.keys() == b.keys()
        for key in a:
            assert a[key].dtype == b[key].dtype, key
            # the prepared images are kept as uint8: at most half a grey level off
            tolerance = 0.5 / 255 + 1e-6 if key.startswith("image") else 1e-4
            assert torch.allclose(a[key].float(), b[key].float(), atol=tolerance), key
    prepared = precomputed.prepared_views()[0]
    assert prepared["image"].dtype == torch.uint8 and prepared["mask"].dtype == torch.bool
    # a worker gets the prepared views with the dataset, not making them again
    assert pickle.loads(pickle.dumps(precomputed))._prepared is not None


def test_precomputed_views_refuse_online_mode_and_too_little_memory(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="data.precompute_views"):
        datamodule(tmp_path, mode="online", precompute_views=True)
    dataset = datamodule(tmp_path, mode="bank", precompute_views=True).dataset("train")
    monkeypatch.setattr(sources_module, "available_memory_bytes", lambda: 1000)
    with pytest.raises(MemoryError, match="data.precompute_views=false"):
        dataset[0]


def test_workers_share_the_views_prepared_once_in_the_main_process(tmp_path, monkeypatch):
    arguments = dict(mode="bank", precompute_views=True, train_pairs=8, batch_size=2)
    single = datamodule(tmp_path, **arguments).train_dataloader()
    expected = torch.cat([batch["image_src"] for batch in single])
    calls = []
    prepare = sources_module.ViewBank.prepare

    def counted(self, pair):
        calls.append(pair)
        return prepare(self, pair)

    monkeypatch.setattr(sources_module.ViewBank, "prepare", counted)
    loader = datamodule(tmp_path, num_workers=2, **arguments).train_dataloader()
    assert len(calls) == 1  # here, before any worker starts; the workers receive the result
    assert torch.equal(torch.cat([batch["image_src"] for batch in loader]), expected)


def test_two_workers_yield_distinct_samples(tmp_path):
    dm = datamodule(tmp_path, num_workers=2, train_pairs=8, batch_size=2)
    batches = list(dm.train_dataloader())
    images = torch.cat([b["image_src"] for b in batches]).flatten(1)
    assert len(images) == 8
    assert len({tuple(row[:200].tolist()) for row in images}) == 8
    # and the same pairs as the single-process loader, in the same order
    single = list(
        datamodule(tmp_path, num_workers=0, train_pairs=8, batch_size=2).train_dataloader()
    )
    assert torch.equal(torch.cat([b["image_src"] for b in single]).flatten(1), images)


def test_bad_values_fail_before_work(tmp_path):
    with pytest.raises(AssetError, match="unknown object"):
        datamodule(tmp_path, objects=["003_cracker_box", "999_unicorn"])
    with pytest.raises(ValueError, match="data.mode"):
        datamodule(tmp_path, mode="stream")
    with pytest.raises(ValueError, match="data.batch_size"):
        datamodule(tmp_path, batch_size=0)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    with pytest.raises(PermissionError, match="data.cache_dir"):
        datamodule(tmp_path, mode="bank", cache_dir=str(blocker / "cache"))


def test_iterating_a_split_yields_its_length(tmp_path):
    dataset = datamodule(tmp_path).dataset("val")
    assert len(list(dataset)) == len(dataset) == 4


def test_appearance_changes_training_images_alone_keeping_pairs_and_background(tmp_path):
    pair = PairConfig(centering=True, object_size=0.6, mask_background=True)
    arguments = dict(mode="bank", views_per_object=9, pair=pair, precompute_views=True)
    plain = datamodule(tmp_path, **arguments)
    jitter = AppearanceJitter(
        tone_probability=1, shadow_probability=1, blur_probability=1, noise_probability=1
    )
    changed = datamodule(tmp_path, **arguments, appearance=jitter)
    for index in (0, 5, 17):
        a, b = plain.dataset("train")[index], changed.dataset("train")[index]
        assert torch.equal(a["pose"], b["pose"]) and torch.equal(a["mask_src"], b["mask_src"])
        for side in ("src", "tar"):
            image, mask = b[f"image_{side}"], b[f"mask_{side}"]
            assert image.min() >= 0 and image.max() <= 1
            assert (image[:, ~mask] == 0).all()  # the masked background stays black
            assert (image - a[f"image_{side}"]).abs()[:, mask].mean() > 0.01
        # each image its own change: the pair's two differ in how they were changed
        gains = [(b[f"image_{s}"].mean() / a[f"image_{s}"].mean()).item() for s in ("src", "tar")]
        assert abs(gains[0] - gains[1]) > 1e-3
    again = datamodule(tmp_path, **arguments, appearance=jitter).dataset("train")[5]
    assert torch.equal(again["image_src"], changed.dataset("train")[5]["image_src"])
    val = (plain.dataset("val")[0], changed.dataset("val")[0])
    assert torch.equal(val[0]["image_src"], val[1]["image_src"])
