import numpy as np
import pytest

from wbvs_lightning.perturbations import (
    PERTURBATION_KINDS,
    IntrinsicsError,
    Occluder,
    Perturbation,
    PerturbationError,
    SensorNoise,
    add_sensor_noise,
    depth_edges,
    kelvin_to_rgb,
    noise_rng,
)
from wbvs_lightning.sim.draw import DrawRanges, draw_perturbation

POSITION = (0.55, 0.0)
RANGES = DrawRanges(distractors=(2, 3))  # the test pool has three objects besides the target


def test_colour_temperature_has_unit_luminance_warm_red_and_cool_blue():
    luminance = np.array([0.2126, 0.7152, 0.0722])
    for kelvin in (2700, 4000, 6500):
        assert kelvin_to_rgb(kelvin) @ luminance == pytest.approx(1.0, abs=1e-9)
    warm, white, cool = kelvin_to_rgb(2700), kelvin_to_rgb(6500), kelvin_to_rgb(12000)
    assert warm[0] > warm[1] > warm[2]
    assert np.abs(white - 1).max() < 0.1  # 6500 K is about the display white point
    assert cool[2] > cool[0]


def test_occluder_path_runs_from_start_to_end_over_its_steps():
    occluder = Occluder("box", 0.15, 0.2, 2, 5, (0.0, 0.5), (1.0, 0.5), 0.0, (1, 0, 0))
    assert occluder.image_point(1) is None and occluder.image_point(7) is None
    assert occluder.image_point(2) == (0.0, 0.5) and occluder.image_point(6) == (1.0, 0.5)
    assert occluder.image_point(4) == pytest.approx((0.5, 0.5))
    # its thickness is 15 % of the image width at its depth
    assert occluder.size_m(90.0) == pytest.approx(0.15 * 2 * 0.2, rel=1e-9)


def test_intrinsics_error_scales_focal_lengths_and_shifts_the_centre():
    K = np.array([[400.0, 0, 192], [0, 400.0, 192], [0, 0, 1]])
    wrong = IntrinsicsError((1.05, 0.97), (0.01, -0.02)).apply(K, 384)
    assert wrong[0, 0] == pytest.approx(420) and wrong[1, 1] == pytest.approx(388)
    assert wrong[0, 2] == pytest.approx(192 + 3.84) and wrong[1, 2] == pytest.approx(192 - 7.68)
    assert K[0, 0] == 400  # the camera's own K is left alone


def test_sensor_noise_is_seeded_grows_with_distance_and_leaves_holes_at_depth_edges():
    depth = np.full((64, 64), 0.5, np.float32)
    depth[:, 32:] = 1.0  # an edge between column 31 and 32
    rgb = np.full((64, 64, 3), 128, np.uint8)
    noise = SensorNoise(rgb_sigma=4.0, depth_k=0.004, edge_hole_px=2, dropout=0.0)
    a = add_sensor_noise(rgb, depth, noise, noise_rng(7, 3))
    b = add_sensor_noise(rgb, depth, noise, noise_rng(7, 3))
    c = add_sensor_noise(rgb, depth, noise, noise_rng(7, 4))
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[1], c[1])
    noisy_rgb, noisy_depth = a
    assert 3.0 < (noisy_rgb.astype(float) - 128).std() < 5.0
    assert (noisy_depth[:, 29:35] == 0).all()  # the edge and 2 px each side
    assert (noisy_depth[:, :28] > 0).all() and (noisy_depth[:, 36:] > 0).all()
    near, far = (noisy_depth[:, :28] - 0.5).std(), (noisy_depth[:, 36:] - 1.0).std()
    assert near == pytest.approx(0.004 * 0.25, rel=0.1)
    assert far == pytest.approx(0.004 * 1.0, rel=0.1)
    assert depth_edges(np.full((8, 8), 0.5)).sum() == 0


def test_a_perturbation_round_trips_through_json_and_bad_fields_are_named(pool):
    rng = np.random.default_rng(3)
    drawn = draw_perturbation(PERTURBATION_KINDS, rng, pool[0], POSITION, pool, RANGES)
    assert drawn.kinds == PERTURBATION_KINDS
    assert Perturbation.from_json(drawn.to_json(), "episode 0") == drawn
    raw = drawn.to_json()
    raw["light"]["intensity"] = -1.0
    with pytest.raises(
        PerturbationError, match=r"episode 0: light.intensity=-1.0 must be a number in \(0, 10\]"
    ):
        Perturbation.from_json(raw, "episode 0")
    raw = drawn.to_json() | {"kinds": ["light"]}
    with pytest.raises(PerturbationError, match="do not match"):
        Perturbation.from_json(raw, "episode 0")
    raw = drawn.to_json()
    raw["noise"] = {"rgb_sigma": 2.0}
    with pytest.raises(PerturbationError, match="episode 0: noise must be an object with"):
        Perturbation.from_json(raw, "episode 0")


def test_standard_normal_is_seeded_and_has_unit_spread():
    from wbvs_lightning.perturbations import standard_normal

    a = standard_normal(np.random.default_rng(5), (200_000,))
    assert a.dtype == np.float32
    assert np.array_equal(a, standard_normal(np.random.default_rng(5), (200_000,)))
    assert abs(a.mean()) < 0.02 and a.std() == pytest.approx(1.0, abs=0.02)
    assert (np.abs(a) > 2).mean() == pytest.approx(0.0455, abs=0.005)  # a normal's tails
