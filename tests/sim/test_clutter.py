import numpy as np
import pytest

from wbvs_lightning.sim.assets import load_objects
from wbvs_lightning.sim.clutter import ClutterConfig, ClutterRenderer

SMALL = ClutterConfig(image_size=96, distractors=(2, 3))


@pytest.fixture(scope="module")
def renderer():
    labelled = load_objects(["003_cracker_box", "009_gelatin_box"])
    pool = load_objects(["004_sugar_box", "007_tuna_fish_can", "008_pudding_box"])
    return ClutterRenderer(labelled, pool, SMALL)


def test_labels_name_the_labelled_objects_and_nothing_else(renderer):
    seen = set()
    for index in range(8):
        image = renderer.render(index % 2, np.random.default_rng([3, index]))
        assert image.rgb.shape == (96, 96, 3) and image.rgb.dtype == np.uint8
        assert image.labels.shape == (96, 96) and image.labels.dtype == np.uint8
        assert set(np.unique(image.labels)) <= {0, 1, 2}
        # the object asked for is in view
        assert (image.labels == index % 2 + 1).sum() >= SMALL.min_visible_px
        seen |= set(np.unique(image.labels).tolist())
    assert seen == {0, 1, 2}


def test_an_image_is_a_function_of_its_seed(renderer):
    first = renderer.render(1, np.random.default_rng(11))
    renderer.render(0, np.random.default_rng(12))  # another image in between
    again = renderer.render(1, np.random.default_rng(11))
    np.testing.assert_array_equal(first.rgb, again.rgb)
    np.testing.assert_array_equal(first.labels, again.labels)
    other = renderer.render(1, np.random.default_rng(13))
    assert not np.array_equal(first.rgb, other.rgb)


def test_a_labelled_object_standing_as_a_distractor_keeps_its_label(renderer):
    """Three of the four other objects stand around the cracker box: the gelatin box (label 2)
    is among them in most images, and labelled as itself."""
    crowded = ClutterRenderer(
        renderer.objects, renderer.pool[2:], ClutterConfig(image_size=96, distractors=(3, 3))
    )
    shown = [crowded.render(0, np.random.default_rng([5, index])).labels for index in range(6)]
    assert all((labels == 1).any() for labels in shown)
    assert sum((labels == 2).any() for labels in shown) >= 2


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="radius_range"):
        ClutterConfig(radius_range=(0.9, 0.3))
    with pytest.raises(ValueError, match="occluder_probability"):
        ClutterConfig(occluder_probability=1.5)
    with pytest.raises(ValueError, match="distractors"):
        ClutterConfig(distractors=(3, 1))
