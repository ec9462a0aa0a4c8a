"""Cluttered tabletop renders with per-pixel object labels, for training a segmenter.

Each image is the servo benchmark's world (``world.py``) drawn afresh: one of the labelled
objects on the table (or on a random background, the table left out), 0-5 others around it
(any of the pool, labelled ones keeping their label), another light, an occluder in front of
the camera and RGB sensor noise, each with its own odds, seen by a free camera of the wrist
camera's resolution and field of view from anywhere the servo's cameras go. Labels come from
SAPIEN's per-actor segmentation: 0 is everything else, ``i + 1`` the ``i``-th labelled object.
"""

import math
from dataclasses import dataclass

import numpy as np
import torch

from ..geometry import intrinsics_from_fov, sample_camera_poses
from ..perturbations import (
    SCENE_DIRECTIONAL,
    SCENE_LIGHT_DIRECTION,
    SensorNoise,
    add_rgb_noise,
    occluder_transform,
)
from .assets import ObjectAsset
from .draw import DrawRanges, draw_distractors, draw_light, draw_noise, draw_occluder
from .props import (
    TABLE_COLOR,
    add_table,
    build_occluder,
    ensure_render_environment,
    opencv_to_sapien_pose,
    place,
    set_light,
)
from .scene import random_background


@dataclass(frozen=True)
class ClutterConfig:
    """How cluttered training images are drawn: camera ``radius_range`` (m) about the labelled
    object, above ``min_elevation_deg``, looking at a point up to ``lookat_jitter`` m from it
    (so it is seen off centre too, and cut by the border); ``distractors`` (low, high) other
    objects; and the odds of the table (else a random background), a changed light, an
    occluder and sensor noise. The range spans the servo's cameras: 0.4-0.5 m (``ycb6.json``),
    0.5-0.9 m (``ycb6_cns.json``), and the close views a coarse step overshooting into (a
    segmenter trained from 0.3 m on lost a tomato soup can that filled such a view)."""

    image_size: int = 384
    fov_deg: float = 45.0
    radius_range: tuple[float, float] = (0.2, 0.9)
    min_elevation_deg: float = 20.0
    lookat_jitter: float = 0.1
    distractors: tuple[int, int] = (0, 5)
    table_probability: float = 0.7
    light_probability: float = 0.8
    occluder_probability: float = 0.4
    noise_probability: float = 0.5
    min_visible_px: int = 64

    def __post_init__(self) -> None:
        low, high = self.radius_range
        if not 0.05 <= low <= high <= 5.0:
            raise ValueError(
                f"radius_range={self.radius_range} must be metres, 0.05 <= low <= high"
            )
        if not 0 <= self.distractors[0] <= self.distractors[1]:
            raise ValueError(f"distractors={self.distractors} must be counts (low, high)")
        for key in ("table", "light", "occluder", "noise"):
            value = getattr(self, f"{key}_probability")
            if not 0 <= value <= 1:
                raise ValueError(f"{key}_probability={value} must lie in [0, 1]")
        if not 16 <= self.image_size <= 2048 or not 1 <= self.fov_deg <= 150:
            raise ValueError(f"image_size={self.image_size}, fov_deg={self.fov_deg} out of range")

    @property
    def K(self) -> np.ndarray:
        size = self.image_size
        return intrinsics_from_fov(math.radians(self.fov_deg), size, size).double().numpy()


@dataclass(frozen=True)
class LabelledImage:
    """A cluttered render: uint8 RGB ``(H, W, 3)`` and uint8 labels ``(H, W)`` (0: background,
    ``i + 1``: labelled object ``i``)."""

    rgb: np.ndarray
    labels: np.ndarray


class ClutterRenderer:
    """Renders ``LabelledImage``s of ``objects`` (the labelled ones) among ``pool`` objects
    (distractors only). Built lazily, like ``ObjectRenderer``."""

    def __init__(
        self, objects: list[ObjectAsset], pool: list[ObjectAsset], config: ClutterConfig
    ) -> None:
        self.objects = objects
        ids = {asset.object_id for asset in objects}
        self.pool = objects + [asset for asset in pool if asset.object_id not in ids]
        self.config = config
        self._scene = None

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_scene": None}

    def _build(self) -> None:
        ensure_render_environment()
        import sapien

        scene = sapien.Scene()
        self._light = scene.add_directional_light(SCENE_LIGHT_DIRECTION, [SCENE_DIRECTIONAL] * 3)
        self._default_light_pose = self._light.entity.pose
        config = self.config
        self._camera = scene.add_camera(
            "camera", config.image_size, config.image_size, math.radians(config.fov_deg), 0.01, 10
        )
        self._table, self._table_material = add_table(scene)
        self._entities = []
        for asset in self.pool:
            builder = scene.create_actor_builder()
            builder.add_visual_from_file(str(asset.mesh_path))
            entity = builder.build_kinematic(name=asset.object_id)
            place(entity)
            self._entities.append(entity)
        ids = [entity.per_scene_id for entity in self._entities]
        self._label_of = np.zeros(max(ids) + 1, np.uint8)
        for index in range(len(self.objects)):
            self._label_of[ids[index]] = index + 1
        self._occluder = None
        self._scene = scene

    @property
    def scene(self):
        if self._scene is None:
            self._build()
        return self._scene

    def render(self, object_index: int, rng: np.random.Generator, tries: int = 20) -> LabelledImage:
        """A cluttered image showing at least ``min_visible_px`` pixels of labelled object
        ``object_index`` (the camera is drawn again otherwise)."""
        import sapien

        self.scene  # noqa: B018 - builds on first use
        config = self.config
        ranges = DrawRanges(distractors=config.distractors)
        target = self.pool[object_index]
        position = (rng.uniform(0.35, 0.75), rng.uniform(-0.3, 0.3))
        count = int(rng.integers(config.distractors[0], config.distractors[1] + 1))
        count = min(count, len(self.pool) - 1)
        placed = draw_distractors(target, position, self.pool, rng, count, ranges)
        poses = {d.object_id: sapien.Pose(d.transform()) for d in placed}
        poses[target.object_id] = sapien.Pose([*position, 0.0])
        for asset, entity in zip(self.pool, self._entities, strict=True):
            place(entity, poses.get(asset.object_id))
        on_table = rng.random() < config.table_probability
        place(self._table, sapien.Pose() if on_table else None)
        self._table_material.set_base_color([*self._table_color(rng), 1.0])
        light = draw_light(rng, ranges) if rng.random() < config.light_probability else None
        set_light(self._scene, self._light, light, self._default_light_pose)
        occluder = (
            draw_occluder(rng, ranges) if rng.random() < config.occluder_probability else None
        )
        noise = draw_noise(rng, ranges) if rng.random() < config.noise_probability else None
        centre = np.array([*position, 0.0]) + target.center
        for _ in range(tries):
            generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
            T_world_cam = sample_camera_poses(
                1,
                torch.from_numpy(centre).float(),
                config.radius_range,
                config.lookat_jitter,
                math.radians(config.min_elevation_deg),
                generator,
            )[0].numpy()
            image = self._picture(T_world_cam, occluder, noise, rng)
            if (image.labels == object_index + 1).sum() >= config.min_visible_px:
                return image
        raise RuntimeError(
            f"{target.object_id} was hidden in {tries} cluttered views: lower "
            "clutter.min_visible_px or clutter.occluder_probability"
        )

    def _table_color(self, rng: np.random.Generator) -> np.ndarray:
        if rng.random() < 0.5:
            return np.asarray(TABLE_COLOR)
        return rng.uniform(0.1, 0.9, size=3)

    def _picture(
        self,
        T_world_cam: np.ndarray,
        occluder,
        noise: SensorNoise | None,
        rng: np.random.Generator,
    ) -> LabelledImage:
        import sapien

        if self._occluder is not None:
            self._scene.remove_entity(self._occluder)
            self._occluder = None
        if occluder is not None:
            self._occluder = build_occluder(self._scene, occluder, self.config.fov_deg)
            point = tuple(rng.uniform(0.2, 0.8, size=2))
            matrix = occluder_transform(occluder, point, T_world_cam, self.config.K)
            place(self._occluder, sapien.Pose(matrix))
        self._camera.entity.set_pose(opencv_to_sapien_pose(T_world_cam))
        self._scene.update_render()
        self._camera.take_picture()
        rgb = np.clip(self._camera.get_picture("Color")[..., :3] * 255 + 0.5, 0, 255)
        rgb = rgb.astype(np.uint8)
        segmentation = self._camera.get_picture("Segmentation")[..., 1]
        nothing = segmentation == 0
        rgb[nothing] = random_background(rng, self.config.image_size)[nothing]
        if noise is not None:
            rgb = add_rgb_noise(rgb, noise, rng)
        labels = self._label_of[np.minimum(segmentation, len(self._label_of) - 1)]
        labels[segmentation >= len(self._label_of)] = 0
        return LabelledImage(rgb, labels)
