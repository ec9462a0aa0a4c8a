import math

import numpy as np
import pytest
import torch

from wbvs_lightning.geometry import (
    camera_points_to_pixels,
    look_at_to_pose,
    transform_invert,
    transform_points,
)
from wbvs_lightning.recipe import RenderConfig
from wbvs_lightning.sim.props import PARKED, place
from wbvs_lightning.sim.scene import ObjectRenderer


def test_view_arrays(rendered_views, small_render):
    size = small_render.render_size
    for _, view in rendered_views:
        assert view.rgb.shape == (size, size, 3) and view.rgb.dtype == np.uint8
        assert view.mask.shape == (size, size) and view.mask.dtype == bool
        assert view.mask.mean() >= small_render.min_mask_fraction
        assert not view.mask[0].any() and not view.mask[:, -1].any()  # not truncated
        distance = np.linalg.norm(view.T_world_cam[:3, 3])
        depth = view.depth[view.mask]
        assert depth.min() > 0.2 and depth.max() < distance + 0.25


def test_intrinsics_match_sapien(renderer):
    camera_K = renderer._camera.get_intrinsic_matrix() if renderer._scene else None
    if camera_K is None:
        renderer.scene  # noqa: B018 - builds the scene
        camera_K = renderer._camera.get_intrinsic_matrix()
    assert np.allclose(camera_K, renderer.config.render_K.numpy(), atol=1e-3)


def test_projected_mesh_matches_the_mask(assets):
    """The frame conversion at the simulator's edge: the mesh projected with our OpenCV pose
    and K covers the rendered mask."""
    config = RenderConfig(image_size=96, max_occluders=0, background="black")
    renderer = ObjectRenderer(assets[:1], config)
    center = torch.from_numpy(assets[0].center)
    eye = center + torch.tensor([0.35, -0.2, 0.25])
    T = look_at_to_pose(eye[None], center[None], torch.tensor([0.6]))[0]
    view = renderer.render(0, T.numpy(), np.random.default_rng(0))
    points = transform_points(transform_invert(T), torch.from_numpy(assets[0].points))
    pixels = camera_points_to_pixels(config.render_K, points).numpy()
    v, u = np.nonzero(view.mask)
    assert abs(pixels[:, 0].min() - u.min()) < 2 and abs(pixels[:, 0].max() - (u.max() + 1)) < 2
    assert abs(pixels[:, 1].min() - v.min()) < 2 and abs(pixels[:, 1].max() - (v.max() + 1)) < 2
    assert (view.rgb[~view.mask] == 0).all()  # black background
    depth_at_center = view.depth[96, 96]  # render_size 192
    assert depth_at_center == pytest.approx(float((eye - center).norm()), abs=0.1)


def test_rendering_is_deterministic(assets, small_render):
    first = ObjectRenderer(assets, small_render).sample_view(1, np.random.default_rng(7))
    second = ObjectRenderer(assets, small_render).sample_view(1, np.random.default_rng(7))
    assert np.array_equal(first.rgb, second.rgb) and np.array_equal(first.mask, second.mask)
    other = ObjectRenderer(assets, small_render).sample_view(1, np.random.default_rng(8))
    assert not np.array_equal(first.rgb, other.rgb)


def test_a_given_light_is_kept_and_a_drawn_one_varies(assets, small_render):
    renderer = ObjectRenderer(assets, small_render)
    T = renderer.sample_pose(0, np.random.default_rng(3))
    light = renderer.draw_light(np.random.default_rng(0))
    other = renderer.draw_light(np.random.default_rng(1))
    # background and occluders from one seed: only the light differs between the renders
    lit = [renderer.render(0, T, np.random.default_rng(5), chosen) for chosen in (light, other)]
    again = renderer.render(0, T, np.random.default_rng(5), light)
    assert np.array_equal(lit[0].rgb, again.rgb)
    object_pixels = lit[0].mask & lit[1].mask
    difference = np.abs(lit[0].rgb.astype(int) - lit[1].rgb.astype(int))[object_pixels]
    assert difference.mean() > 5  # grey levels
    fixed = ObjectRenderer(assets, RenderConfig(image_size=64, randomize_lighting=False))
    assert fixed.draw_light(np.random.default_rng(0)) is None


def test_occluders_hide_part_of_the_object(assets):
    base = RenderConfig(image_size=64, max_occluders=0, randomize_lighting=False)
    occluded = RenderConfig(
        image_size=64, max_occluders=3, occluder_probability=1.0, randomize_lighting=False
    )
    T = ObjectRenderer(assets, base).sample_pose(0, np.random.default_rng(3))
    fractions = []
    for seed in range(6):
        clear = ObjectRenderer(assets, base).render(0, T, np.random.default_rng(seed)).mask
        hidden = ObjectRenderer(assets, occluded).render(0, T, np.random.default_rng(seed)).mask
        assert not (hidden & ~clear).any()  # occluders only remove object pixels
        fractions.append(hidden.sum() / clear.sum())
    assert min(fractions) < 0.97  # some views lose part of the object ...
    assert max(fractions) > 0.2  # ... but not all of it


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("radius_range", (0.6, 0.4)),
        ("radius_range", (0.0, 0.5)),
        ("fov_deg", 0.5),
        ("fov_deg", 200.0),
        ("image_size", 4),
        ("background", "plaid"),
        ("lights", -1),
    ],
)
def test_bad_render_values_name_the_key(field, value):
    with pytest.raises(ValueError, match=f"render.{field}"):
        RenderConfig(**{field: value})


def test_straight_down_camera_renders(assets):
    config = RenderConfig(image_size=48, max_occluders=0)
    renderer = ObjectRenderer(assets[:1], config)
    center = torch.from_numpy(assets[0].center)
    T = look_at_to_pose((center + torch.tensor([0, 0, 0.5]))[None], center[None])[0]
    view = renderer.render(0, T.numpy(), np.random.default_rng(0))
    v, u = np.nonzero(view.mask)
    assert math.hypot(u.mean() + 0.5 - 48, v.mean() + 0.5 - 48) < 8  # render_size 96


def test_parked_meshes_are_left_out_of_the_renders_and_change_no_pixel(assets, small_render):
    import sapien

    renderer = ObjectRenderer(assets, small_render)
    T = renderer.sample_pose(1, np.random.default_rng(4))
    shown = renderer.render(1, T, np.random.default_rng(6))
    bodies = [
        entity.find_component_by_type(sapien.render.RenderBodyComponent)
        for entity in renderer._object_entities
    ]
    assert [body.is_enabled for body in bodies] == [False, True, False]
    for body in bodies:  # drawn far away, as before parking left them out
        body.enable()
    drawn = renderer.render(1, T, np.random.default_rng(6))
    for a, b in [(shown.rgb, drawn.rgb), (shown.mask, drawn.mask), (shown.depth, drawn.depth)]:
        assert np.array_equal(a, b)
    entity = renderer._object_entities[0]
    place(entity, sapien.Pose([0.0, 0.0, 0.0]))
    assert bodies[0].is_enabled
    place(entity)
    assert not bodies[0].is_enabled and np.allclose(entity.pose.p, PARKED)


def test_uniform_elevation_sampling_reaches_the_renderer(assets):
    center = assets[0].center
    share_above_70 = {}
    for sampling in ("area", "uniform"):
        renderer = ObjectRenderer(assets[:1], RenderConfig(elevation_sampling=sampling))
        offsets = renderer.sample_pose(0, np.random.default_rng(0), n=4000)[:, :3, 3] - center
        sine = offsets[:, 2] / np.linalg.norm(offsets, axis=1)
        share_above_70[sampling] = float((sine > math.sin(math.radians(70))).mean())
    assert share_above_70["area"] == pytest.approx(0.073, abs=0.015)
    assert share_above_70["uniform"] == pytest.approx(0.25, abs=0.025)


def test_elevation_sampling_is_checked_and_keys_only_where_set():
    assert "elevation_sampling" not in RenderConfig().to_dict()  # old banks keep their keys
    assert RenderConfig(elevation_sampling="uniform").to_dict()["elevation_sampling"] == "uniform"
    with pytest.raises(ValueError, match="elevation_sampling"):
        RenderConfig(elevation_sampling="polar")
