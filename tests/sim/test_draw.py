"""Drawing perturbations (``sim.draw``) and staging them in the servo scene (``sim.robot``)."""

import math

import numpy as np

from wbvs_lightning.perturbations import PERTURBATION_KINDS, LightChange, Occluder, Perturbation
from wbvs_lightning.sim.draw import DrawRanges, draw_perturbation, footprint
from wbvs_lightning.sim.robot import PandaScene, RobotSceneConfig

POSITION = (0.55, 0.0)
# a view of the cracker box from above and in front, reachable
Q_VIEW = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])
RANGES = DrawRanges(distractors=(2, 3))  # the test pool has three objects besides the target


def test_drawn_perturbations_are_seeded_and_within_their_ranges(pool):
    first = draw_perturbation(
        PERTURBATION_KINDS, np.random.default_rng(11), pool[0], POSITION, pool
    )
    again = draw_perturbation(
        PERTURBATION_KINDS, np.random.default_rng(11), pool[0], POSITION, pool
    )
    assert first == again
    for seed in range(8):
        drawn = draw_perturbation(
            PERTURBATION_KINDS, np.random.default_rng(seed), pool[0], POSITION, pool, RANGES
        )
        assert 0.3 <= drawn.light.intensity <= 2.0 and 2700 <= drawn.light.kelvin <= 6500
        assert drawn.light.direction[2] < 0  # shines down
        assert 0.10 <= drawn.occluder.width_fraction <= 0.18
        assert 2 <= len(drawn.distractors) <= 3  # the pool has three others
        assert all(0.02 <= abs(s - 1) <= 0.05 for s in drawn.intrinsics.focal_scale)
        circles = [footprint(pool[0])]
        circles[0] = (circles[0][0] + np.asarray(POSITION), circles[0][1])
        for distractor in drawn.distractors:
            asset = next(a for a in pool if a.object_id == distractor.object_id)
            assert asset is not pool[0]
            centre, radius = footprint(asset)
            circles.append((distractor.transform()[:2, :2] @ centre + distractor.position, radius))
        for i, (c, r) in enumerate(circles[1:], 1):
            for c2, r2 in circles[1:i]:
                assert np.linalg.norm(c - c2) >= r + r2 - 0.01 - 1e-9  # no two overlap
            gap = np.linalg.norm(c - circles[0][0]) - r - circles[0][1]
            assert gap >= -0.01 - 1e-9  # standing around the target, touching at most


def test_a_staged_perturbation_renders_the_same_images_twice(pool):
    perturbation = draw_perturbation(
        PERTURBATION_KINDS, np.random.default_rng(5), pool[0], POSITION, pool, RANGES
    )
    perturbation = Perturbation(
        perturbation.seed,
        light=perturbation.light,
        distractors=perturbation.distractors,
        occluder=Occluder("sphere", 0.18, 0.15, 1, 1, (0.5, 0.5), (0.5, 0.5), 0.0, (0, 0, 1)),
        noise=perturbation.noise,
    )
    scene = PandaScene(pool[0], RobotSceneConfig(image_size=96))

    def images():
        scene.stage(perturbation)
        return [scene.render(Q_VIEW, step) for step in (None, 0, 1)]

    first, second = images(), images()
    for a, b in zip(first, second, strict=True):
        assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)
    target, start, occluded = first
    assert not np.array_equal(target.rgb, start.rgb)  # another light and noise image
    assert np.array_equal(target.mask, start.mask)  # the occluder is out at step 0
    centre = (slice(44, 52), slice(44, 52))  # inside the 17 px disc about the image centre
    assert occluded.mask.sum() < start.mask.sum() and not occluded.mask[centre].any()
    assert (occluded.depth[centre][occluded.depth[centre] > 0] < 0.2).all()
    scene.stage(None)
    clean = scene.render(Q_VIEW)
    assert not np.array_equal(clean.rgb, target.rgb)  # the distractors and the noise are gone


def test_the_light_change_keeps_the_target_image_and_changes_the_current_ones(pool):
    scene = PandaScene(pool[0], RobotSceneConfig(image_size=64))
    scene.stage(None)
    clean = scene.render(Q_VIEW, 0)
    dim = LightChange(0.3, 2700.0, (0.0, 0.0, -1.0))
    scene.stage(Perturbation(0, light=dim))
    target, current = scene.render(Q_VIEW), scene.render(Q_VIEW, 0)
    assert np.array_equal(target.rgb, clean.rgb)
    inside = clean.mask
    assert current.rgb[inside].mean() < 0.8 * clean.rgb[inside].mean()  # 0.3x, after gamma
    red, blue = current.rgb[inside][:, 0].mean(), current.rgb[inside][:, 2].mean()
    assert red / blue > clean.rgb[inside][:, 0].mean() / clean.rgb[inside][:, 2].mean()
    assert math.isclose(float(np.linalg.norm(dim.direction)), 1.0)
