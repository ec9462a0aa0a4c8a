"""A finished run reloads from its checkpoint alone, with its input recipe, and is checked."""

import shutil

import pytest
import torch
import yaml

from tests.test_cli import MAIN, ROOT, TINY, fit, run_args
from wbvs_lightning.cli import lightning_cli
from wbvs_lightning.models import EquivariantModule, RPRModule
from wbvs_lightning.recipe import InputRecipe, RecipeError
from wbvs_lightning.runs import RunError, load_run


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("run")
    run = fit(tmp_path, "--data.pair.object_size=0.6")
    return tmp_path, run


def test_a_run_reloads_without_its_config_or_cache(trained, tmp_path):
    source, run = trained
    alone = tmp_path / "elsewhere.ckpt"  # outside any run folder, no cache next to it
    shutil.copy(run / "checkpoints" / "last.ckpt", alone)
    loaded = load_run(alone)
    assert isinstance(loaded.model, EquivariantModule) and not loaded.model.training
    assert loaded.recipe == InputRecipe(32, 1, 45.0, True, 0.6, True)
    weights = torch.load(alone, weights_only=True)["state_dict"]
    for key, value in loaded.model.state_dict().items():
        assert torch.equal(value, weights[key]), key
    assert loaded.model.extractor.feature_dim == 12  # the tiny config's nets, not the defaults


def test_a_checkpoint_of_an_older_version_uses_its_run_config(trained, tmp_path):
    _, run = trained
    state = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)
    for key in ("extractor", "transformer"):
        state["hyper_parameters"].pop(key)
    legacy = tmp_path / "runs" / "old" / "version_0"
    (legacy / "checkpoints").mkdir(parents=True)
    torch.save(state, legacy / "checkpoints" / "best.ckpt")
    with pytest.raises(RunError, match="does not record its nets"):
        load_run(legacy / "checkpoints" / "best.ckpt")
    shutil.copy(run / "config.yaml", legacy / "config.yaml")
    assert load_run(legacy / "checkpoints" / "best.ckpt").model.extractor.feature_dim == 12


def test_a_checkpoint_from_before_the_one_recipe_loads_with_its_datas_recipe(trained, tmp_path):
    """Models once kept ``image_size`` and ``centred`` for their recipe; such a checkpoint
    loads with the recipe of its data's render and pair settings, and the same weights."""
    source, run = trained
    state = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)
    saved = state["hyper_parameters"]
    recipe = saved.pop("recipe")
    saved |= {"image_size": recipe["image_size"], "centred": recipe["centering"]}
    old = tmp_path / "old.ckpt"
    torch.save(state, old)
    loaded = load_run(old)
    assert loaded.model.recipe == InputRecipe(32, 1, 45.0, True, 0.6, True) == loaded.recipe
    for key, value in loaded.model.state_dict().items():
        assert torch.equal(value, state["state_dict"][key]), key
    resumed = lightning_cli(
        ["fit", "-c", MAIN, "-c", TINY, *run_args(tmp_path), "--data.pair.object_size=0.6"]
        + [f"--data.cache_dir={source / 'cache'}", "--trainer.max_steps=4", f"--ckpt_path={old}"]
    )
    assert resumed.trainer.global_step == 4


def test_missing_truncated_and_foreign_checkpoints_are_refused(trained, tmp_path):
    _, run = trained
    with pytest.raises(RunError, match="not found"):
        load_run(tmp_path / "nothing.ckpt")
    truncated = tmp_path / "truncated.ckpt"
    truncated.write_bytes((run / "checkpoints" / "last.ckpt").read_bytes()[:2000])
    with pytest.raises(RunError, match="not a readable checkpoint"):
        load_run(truncated)
    foreign = tmp_path / "foreign.ckpt"
    torch.save({"state_dict": {}, "hyper_parameters": {"lr": 1.0}}, foreign)
    with pytest.raises(RunError, match="not a checkpoint of a wbvs_lightning fit run"):
        load_run(foreign)


def test_resuming_on_other_images_names_every_difference(trained):
    source, run = trained
    with pytest.raises(RecipeError, match="data.pair.object_size=0.7 \\(trained with 0.6\\)"):
        lightning_cli(
            ["fit", "-c", MAIN, "-c", TINY, *run_args(source), "--trainer.max_steps=5"]
            + [f"--ckpt_path={run / 'checkpoints' / 'last.ckpt'}"]
        )


def test_the_rpr_model_reloads_as_itself(tmp_path):
    run = fit(tmp_path, "-c", str(ROOT / "sweeps" / "rpr.yaml"))
    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert "RPRModule" in saved["model"]["class_path"]
    assert isinstance(load_run(run / "checkpoints" / "best.ckpt").model, RPRModule)
