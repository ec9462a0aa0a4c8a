"""Views folders (transforms.json): export-views round-trips a bank, fit trains on a folder,
and bad folders are one-line errors."""

import json

import numpy as np
import pytest
from PIL import Image

from tests.test_cli import MAIN, TINY, run_args
from wbvs_lightning.cli import main
from wbvs_lightning.data import PairConfig
from wbvs_lightning.data.folders import (
    FolderSource,
    ViewFolderError,
    read_views_folder,
    split_views,
)
from wbvs_lightning.data.sources import ViewBank
from wbvs_lightning.experiments.lightning import lightning_cli
from wbvs_lightning.recipe import RenderConfig
from wbvs_lightning.sim.assets import load_objects

OBJECTS = ["003_cracker_box", "009_gelatin_box"]
RENDER = RenderConfig(image_size=32, supersample=1)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("views")
    cache = root / "cache"
    main(
        ["export-views", "--out", str(root / "views"), "--objects", *OBJECTS]
        + ["--views-per-object", "8", "--image-size", "32", "--cache-dir", str(cache)]
    )
    bank = ViewBank(load_objects(OBJECTS), RENDER, 8, 0, cache)
    return root / "views", bank


def test_export_views_round_trips_the_bank(exported):
    folder, bank = exported
    for index, object_id in enumerate(OBJECTS):
        views = read_views_folder(folder / object_id)
        arrays = bank.arrays[index]
        assert views.name == object_id and len(views) == 8
        assert np.array_equal(views.rgb, arrays["rgb"]) and np.array_equal(
            views.mask, arrays["mask"]
        )
        np.testing.assert_allclose(views.T_world_cam, arrays["T_world_cam"], atol=1e-6)
        np.testing.assert_allclose(views.K[0], RENDER.render_K.numpy(), rtol=1e-6)
    content = json.loads((folder / OBJECTS[0] / "transforms.json").read_text())
    # camera-to-world in the OpenGL convention: the camera looks down its -z
    T_world_gl = np.array(content["frames"][0]["transform_matrix"])
    np.testing.assert_allclose(
        T_world_gl[:3, 2], -bank.arrays[0]["T_world_cam"][0][:3, 2], atol=1e-6
    )


def test_folder_views_prepare_as_the_bank_does(exported):
    folder, bank = exported
    views = read_views_folder(folder / OBJECTS[0])
    pair = PairConfig(object_size=0.6)
    from_folder = FolderSource([views], RENDER).prepare(pair)[0]
    from_bank = bank.prepare(pair)[0]
    assert (from_folder["image"] - from_bank["image"]).abs().max() < 1e-5
    splits = split_views(views, 2, seed=0)
    assert [len(splits[s]) for s in ("train", "val", "test")] == [4, 2, 2]
    with pytest.raises(ViewFolderError, match="lower data.eval_views_per_object"):
        split_views(views, 4, seed=0)


def test_fit_trains_on_views_folders(exported, tmp_path):
    folder, _ = exported
    objects = ",".join(str(folder / o) for o in OBJECTS)
    lightning_cli(
        ["fit", "-c", MAIN, "-c", TINY, *run_args(tmp_path)]
        + ["--data.mode=folder", f"--data.objects=[{objects}]", "--data.eval_views_per_object=2"]
    )
    run = next((tmp_path / "runs").glob("*/version_*"))
    assert (run / "checkpoints" / "last.ckpt").is_file()
    metrics = (run / "metrics.csv").read_text()
    assert "val/rot_err_median/003_cracker_box" in metrics


def _copy(folder, tmp_path, name):
    import shutil

    target = tmp_path / name
    shutil.copytree(folder, target)
    return target


@pytest.mark.parametrize(
    "damage, message",
    [
        ("missing image", "not found"),
        ("small mask", "must both be h x w"),
        ("scaled pose", "not a rigid camera-to-world pose"),
        ("one frame", "a pair needs at least 2 views"),
        ("no index", "transforms.json not found"),
    ],
)
def test_bad_folders_say_what_to_fix(exported, tmp_path, damage, message):
    folder = _copy(exported[0] / OBJECTS[0], tmp_path, "bad")
    index = folder / "transforms.json"
    content = json.loads(index.read_text())
    if damage == "missing image":
        (folder / content["frames"][3]["file_path"]).unlink()
    elif damage == "small mask":
        Image.fromarray(np.zeros((16, 16), np.uint8)).save(
            folder / content["frames"][1]["mask_path"]
        )
    elif damage == "scaled pose":
        content["frames"][2]["transform_matrix"][0][0] *= 2
    elif damage == "one frame":
        content["frames"] = content["frames"][:1]
    if damage == "no index":
        index.unlink()
    else:
        index.write_text(json.dumps(content))
    with pytest.raises(ViewFolderError, match=message):
        read_views_folder(folder)
