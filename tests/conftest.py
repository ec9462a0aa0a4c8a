import numpy as np
import pytest

from wbvs_lightning.recipe import RenderConfig
from wbvs_lightning.sim.assets import load_objects
from wbvs_lightning.sim.scene import ObjectRenderer

TEST_OBJECTS = ["003_cracker_box", "006_mustard_bottle", "009_gelatin_box"]


@pytest.fixture(scope="session")
def assets():
    return load_objects(TEST_OBJECTS)


@pytest.fixture(scope="session")
def pool():
    """A target (the cracker box) and three other objects to stand beside it."""
    return load_objects(
        ["003_cracker_box", "004_sugar_box", "007_tuna_fish_can", "008_pudding_box"]
    )


@pytest.fixture(scope="session")
def small_render() -> RenderConfig:
    return RenderConfig(image_size=64)


@pytest.fixture(scope="session")
def renderer(assets, small_render):
    return ObjectRenderer(assets, small_render)


@pytest.fixture(scope="session")
def rendered_views(renderer):
    rng = np.random.default_rng(123)
    return [
        (i % len(renderer.objects), renderer.sample_view(i % len(renderer.objects), rng))
        for i in range(9)
    ]


@pytest.fixture(scope="session")
def segmenter_checkpoint(tmp_path_factory):
    """A tiny segmenter of the cracker box and the gelatin box (``tests/segmenter.py``)."""
    from tests.segmenter import fit_segmenter

    return fit_segmenter(tmp_path_factory.mktemp("segmenter"))


@pytest.fixture(scope="session")
def checkpoint(tmp_path_factory):
    """A tiny run of the main job (``tests/fixtures/tiny.yaml``): its last checkpoint."""
    from tests.test_cli import fit

    run = fit(tmp_path_factory.mktemp("run"))
    return run / "checkpoints" / "last.ckpt"


@pytest.fixture(scope="session")
def learnt_segmenter(tmp_path_factory):
    """A tiny segmenter trained long enough to find the cracker box on a plain background."""
    from tests.segmenter import fit_segmenter

    return fit_segmenter(
        tmp_path_factory.mktemp("learnt"),
        "--trainer.max_steps=150",
        "--data.train_images=32",
        "--data.clutter.distractors=[0, 1]",
        "--data.clutter.table_probability=0",
        "--model.init_args.optimizer.init_args.lr=0.01",
    )
