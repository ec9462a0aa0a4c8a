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
