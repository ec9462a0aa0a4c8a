"""SAPIEN rendering of one YCB object seen from a camera, with random light, background and
occluders: the training renders. The SAPIEN helpers it shares with the servo scene and the
cluttered renders are in ``props``."""

import math
from dataclasses import dataclass

import numpy as np
import torch

from ..geometry import (
    sample_camera_poses,
    sample_hemisphere,
    sample_poses_near,
)
from ..recipe import OCCLUDER_SHAPES, RenderConfig, View
from .assets import ObjectAsset
from .props import (
    ensure_render_environment,
    light_frame,
    opencv_to_sapien_pose,
    place,
    take_picture,
)


@dataclass(frozen=True)
class Light:
    """A random scene light: ambient and directional RGB, and the direction the directional
    light shines along, ``(3,)`` in the object's frame."""

    ambient: np.ndarray
    color: np.ndarray
    direction: np.ndarray


def _extent(size: float | tuple[float, ...]) -> float:
    """Largest half extent of an occluder shape, metres."""
    if isinstance(size, float):
        return size
    if len(size) == 2:  # capsule
        return size[0] + size[1]
    return max(size)


class ObjectRenderer:
    """Renders views of one object at a time out of a fixed set. The SAPIEN scene is created on
    first use, so an instance can be made in a parent process and used in DataLoader workers."""

    def __init__(self, objects: list[ObjectAsset], config: RenderConfig) -> None:
        self.objects = objects
        self.config = config
        self._scene = None

    def __getstate__(self) -> dict:
        return {"objects": self.objects, "config": self.config, "_scene": None}

    # -- scene construction ------------------------------------------------------------------
    def _build(self) -> None:
        ensure_render_environment()
        import sapien

        scene = sapien.Scene()
        size = self.config.render_size
        self._camera = scene.add_camera(
            "camera", size, size, math.radians(self.config.fov_deg), 0.01, 10.0
        )
        self._light = scene.add_directional_light([0.3, 0.3, -1.0], [0.8, 0.8, 0.8])
        scene.set_ambient_light([0.35, 0.35, 0.35])
        self._object_entities = []
        for asset in self.objects:
            builder = scene.create_actor_builder()
            builder.add_visual_from_file(str(asset.mesh_path))
            entity = builder.build_kinematic(name=asset.object_id)
            place(entity)
            self._object_entities.append(entity)
        self._occluders = []
        for index, (kind, size_m) in enumerate(OCCLUDER_SHAPES):
            builder = scene.create_actor_builder()
            material = sapien.render.RenderMaterial(base_color=[0.5, 0.5, 0.5, 1.0])
            if kind == "box":
                builder.add_box_visual(half_size=size_m, material=material)
            elif kind == "sphere":
                builder.add_sphere_visual(radius=size_m, material=material)
            else:
                builder.add_capsule_visual(
                    radius=size_m[0], half_length=size_m[1], material=material
                )
            entity = builder.build_kinematic(name=f"occluder_{index}")
            place(entity)
            body = entity.find_component_by_type(sapien.render.RenderBodyComponent)
            self._occluders.append((entity, body.render_shapes[0].material))
        self._scene = scene
        self._active = None

    @property
    def scene(self):
        if self._scene is None:
            self._build()
        return self._scene

    # -- rendering ---------------------------------------------------------------------------
    def render(
        self,
        object_index: int,
        T_world_cam: np.ndarray,
        rng: np.random.Generator,
        light: Light | None = None,
    ) -> View:
        """Render ``object_index`` from the OpenCV pose ``T_world_cam`` (object frame = world)
        under ``light`` (``None``: one drawn from ``rng``); background and occluders are drawn
        from ``rng``."""
        import sapien

        scene = self.scene
        if self._active != object_index:
            if self._active is not None:
                place(self._object_entities[self._active])
            place(self._object_entities[object_index], sapien.Pose())
            self._active = object_index
        light = self.draw_light(rng) if light is None else light
        if light is not None:
            self._set_light(light)
        self._place_occluders(object_index, T_world_cam, rng)
        self._camera.entity.set_pose(opencv_to_sapien_pose(T_world_cam))
        scene.update_render()
        rgb, mask, depth, background = take_picture(
            self._camera, self._object_entities[object_index].per_scene_id
        )
        rgb[background] = self._background(rng)[background]
        return View(rgb, mask, depth, np.asarray(T_world_cam, dtype=np.float32))

    def sample_view(
        self,
        object_index: int,
        rng: np.random.Generator,
        max_tries: int = 50,
        light: Light | None = None,
    ) -> View:
        """Render a random view that shows enough of the object (and, unless truncation is
        allowed, none of it cut by the border); resamples the pose otherwise."""
        for _ in range(max_tries):
            pose = self.sample_pose(object_index, rng)
            view = self.render(object_index, pose, rng, light)
            if self.accepts(view):
                return view
        raise RuntimeError(
            f"no acceptable view of {self.objects[object_index].object_id} in {max_tries} tries: "
            "raise render.radius_range, lower render.min_mask_fraction or allow truncation"
        )

    def sample_pose(self, object_index: int, rng: np.random.Generator, n: int = 1) -> np.ndarray:
        """``(4, 4)`` (or ``(n, 4, 4)``) camera poses from the configured hemisphere."""
        generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
        config = self.config
        poses = sample_camera_poses(
            n,
            torch.from_numpy(self.objects[object_index].center),
            config.radius_range,
            config.lookat_jitter,
            math.radians(config.min_elevation_deg),
            generator,
            config.elevation_sampling == "uniform",
        ).numpy()
        return poses[0] if n == 1 else poses

    def sample_pose_near(
        self,
        object_index: int,
        T_world_cam: np.ndarray,
        angle_range_deg: tuple[float, float],
        rng: np.random.Generator,
        n: int,
    ) -> np.ndarray:
        """``(m, 4, 4)`` poses (``m <= n``) turned about the object by an angle in the range,
        kept above ``min_elevation_deg``."""
        generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
        center = torch.from_numpy(self.objects[object_index].center)
        low, high = (math.radians(a) for a in angle_range_deg)
        poses = sample_poses_near(torch.from_numpy(T_world_cam), center, (low, high), n, generator)
        offset = poses[:, :3, 3] - center
        elevation = torch.asin((offset[:, 2] / offset.norm(dim=-1)).clamp(-1, 1))
        return poses[elevation >= math.radians(self.config.min_elevation_deg)].numpy()

    def accepts(self, view: View) -> bool:
        mask = view.mask
        if mask.mean() < self.config.min_mask_fraction:
            return False
        if self.config.allow_truncation:
            return True
        return not (mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())

    def draw_light(self, rng: np.random.Generator) -> Light | None:
        """A random light (``None``, the fixed one, without ``randomize_lighting``)."""
        if not self.config.randomize_lighting:
            return None
        ambient = rng.uniform(0.15, 0.45) * rng.uniform(0.85, 1.15, size=3)
        direction = -sample_hemisphere(1, torch.Generator().manual_seed(int(rng.integers(2**62))))[
            0
        ]
        color = rng.uniform(0.4, 1.1) * rng.uniform(0.85, 1.15, size=3)
        return Light(ambient, color, direction.numpy().astype(np.float64))

    def _set_light(self, light: Light) -> None:
        import sapien

        self._scene.set_ambient_light(light.ambient.tolist())
        self._light.set_color(light.color.tolist())
        self._light.entity.set_pose(sapien.Pose(light_frame(light.direction)))

    def _place_occluders(
        self, object_index: int, T_world_cam: np.ndarray, rng: np.random.Generator
    ) -> None:
        import sapien

        config = self.config
        count = 0
        if config.max_occluders and rng.random() < config.occluder_probability:
            count = int(rng.integers(1, config.max_occluders + 1))
        asset = self.objects[object_index]
        # only occluders small against the object, so that it stays recognisable
        fitting = [
            i for i, (_, size) in enumerate(OCCLUDER_SHAPES) if _extent(size) <= 0.3 * asset.radius
        ]
        count = min(count, len(fitting))
        chosen = set(rng.choice(fitting, size=count, replace=False).tolist()) if count else set()
        eye = T_world_cam[:3, 3].astype(np.float64)
        right, down = T_world_cam[:3, 0].astype(np.float64), T_world_cam[:3, 1].astype(np.float64)
        for index, (entity, material) in enumerate(self._occluders):
            if index not in chosen:
                place(entity)
                continue
            # on the line of sight, shifted sideways so that it covers part of the object
            along = rng.uniform(0.7, 0.92)
            angle = rng.uniform(-math.pi, math.pi)
            offset = rng.uniform(0.5, 1.0) * asset.radius * along
            point = eye + along * (asset.center - eye)
            point = point + offset * (math.cos(angle) * right + math.sin(angle) * down)
            quaternion = rng.normal(size=4)
            quaternion /= np.linalg.norm(quaternion)
            place(entity, sapien.Pose(point.tolist(), quaternion.tolist()))
            material.set_base_color([*rng.uniform(0.05, 0.95, size=3).tolist(), 1.0])

    def _background(self, rng: np.random.Generator) -> np.ndarray:
        size = self.config.render_size
        if self.config.background == "black":
            return np.zeros((size, size, 3), dtype=np.uint8)
        return random_background(rng, size)


def random_background(rng: np.random.Generator, size: int) -> np.ndarray:
    """A ``(size, size, 3)`` uint8 image: a bilinear ramp between four random colours, with
    grain."""
    corners = rng.uniform(0, 255, size=(2, 2, 3))
    ramp = np.linspace(0.0, 1.0, size)
    top = corners[0, 0] + ramp[:, None] * (corners[0, 1] - corners[0, 0])
    bottom = corners[1, 0] + ramp[:, None] * (corners[1, 1] - corners[1, 0])
    image = top[None] + ramp[:, None, None] * (bottom - top)[None]
    image = image + rng.normal(0, 6, size=image.shape)
    return np.clip(image, 0, 255).astype(np.uint8)
