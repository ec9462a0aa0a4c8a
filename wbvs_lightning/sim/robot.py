"""The servo scene in SAPIEN: the Franka Panda with a wrist camera over a table and one object,
staged with an episode's perturbation (its kinematics: ``kinematics``). Poses are
OpenCV-convention camera poses and ``(4, 4)`` transforms in the robot base frame, which is the
world frame here (base at the origin, z up, table top at z = 0).
"""

import math
import os
from dataclasses import dataclass, replace

import numpy as np
import torch

from ..geometry import intrinsics_from_fov
from ..interrupts import interrupts_held
from ..perturbations import (
    SCENE_AMBIENT,
    SCENE_DIRECTIONAL,
    SCENE_LIGHT_DIRECTION,
    Perturbation,
    add_sensor_noise,
    noise_rng,
    occluder_transform,
)
from ..recipe import View
from .assets import ObjectAsset, load_objects
from .kinematics import HAND_LINK, T_HAND_CAM, panda_urdf_path
from .props import (
    add_table,
    build_occluder,
    ensure_render_environment,
    opencv_to_sapien_pose,
    place,
    sapien_to_opencv_pose,
    set_light,
    take_picture,
)


@dataclass(frozen=True)
class RobotSceneConfig:
    """The servo scene: the wrist camera's resolution and field of view (one camera for every
    controller), the object's placement on the table, and whether the arm is drawn.

    ``render_robot: false`` leaves the Panda's links out of the wrist camera's renders: no link
    appears in any view of the shipped episode files (``tests/sim/test_robot.py`` checks a
    sample), the scene has no shadows, so the images are the same and a render is cheaper.
    Set it for episodes whose camera can see the arm.
    """

    image_size: int = 384
    fov_deg: float = 45.0
    object_position: tuple[float, float] = (0.55, 0.0)
    render_robot: bool = False

    def __post_init__(self) -> None:
        if not 16 <= self.image_size <= 2048:
            raise ValueError(f"image_size={self.image_size!r} must be 16..2048 px")
        if not 1.0 <= self.fov_deg <= 150.0:
            raise ValueError(f"fov_deg={self.fov_deg!r} must be degrees in [1, 150]")
        if len(self.object_position) != 2:
            raise ValueError(f"object_position={self.object_position!r} must be (x, y) metres")

    @property
    def K(self) -> torch.Tensor:
        return intrinsics_from_fov(math.radians(self.fov_deg), self.image_size, self.image_size)

    @property
    def T_world_object(self) -> np.ndarray:
        """``(4, 4)`` float32: the object's frame, on the table at ``object_position``,
        unrotated."""
        transform = np.eye(4, dtype=np.float32)
        transform[:2, 3] = self.object_position
        return transform

    def with_image_size(self, image_size: int | None) -> "RobotSceneConfig":
        return self if image_size is None else replace(self, image_size=image_size)


class PandaScene:
    """SAPIEN scene: the Panda (kinematic, joints set directly), a table, one YCB object and a
    camera mounted on ``panda_hand``; an episode's perturbation (``stage``) adds distractors,
    an occluder, another light for the current images and sensor noise. Built lazily, like
    ``ObjectRenderer``."""

    def __init__(
        self,
        asset: ObjectAsset,
        config: RobotSceneConfig = RobotSceneConfig(),
        urdf_path: str | os.PathLike | None = None,
        asset_root: str | os.PathLike | None = None,
    ) -> None:
        self.asset = asset
        self.config = config
        self.urdf_path = panda_urdf_path(urdf_path)
        self.asset_root = asset_root  # where distractors' meshes are found
        self.perturbation: Perturbation | None = None
        self._scene = None

    @property
    def T_world_object(self) -> np.ndarray:
        """The object's frame (``RobotSceneConfig.T_world_object``)."""
        return self.config.T_world_object

    def _build(self) -> None:
        ensure_render_environment()
        import sapien

        scene = sapien.Scene()
        self._light = scene.add_directional_light(SCENE_LIGHT_DIRECTION, [SCENE_DIRECTIONAL] * 3)
        self._default_light_pose = self._light.entity.pose
        scene.set_ambient_light([SCENE_AMBIENT] * 3)
        self._distractors: dict[str, object] = {}  # object id -> entity, built once, parked
        self._occluder = None
        with interrupts_held():  # SAPIEN's URDF loader imports trimesh as it loads
            loader = scene.create_urdf_loader()
            loader.fix_root_link = True
            self._robot = loader.load(str(self.urdf_path))
        if not self.config.render_robot:
            for link in self._robot.get_links():
                for component in link.entity.components:
                    if isinstance(component, sapien.render.RenderBodyComponent):
                        component.disable()
        add_table(scene)
        builder = scene.create_actor_builder()
        builder.add_visual_from_file(str(self.asset.mesh_path))
        self._object = builder.build_kinematic(name=self.asset.object_id)
        self._object.set_pose(sapien.Pose(self.T_world_object[:3, 3].tolist()))
        hand = next(link for link in self._robot.get_links() if link.name == HAND_LINK)
        self._hand = hand
        self._scene = scene
        self._cameras = {}  # image size -> a wrist camera of that resolution
        self.camera(self.config.image_size)

    def camera(self, image_size: int):
        """The wrist camera streaming ``image_size`` px images: the same pose and field of view
        as the camera's own resolution (a camera's lower-resolution mode), added on first use."""
        if image_size not in self._cameras:
            self._cameras[image_size] = self.scene.add_mounted_camera(
                f"wrist_{image_size}",
                self._hand.entity,
                opencv_to_sapien_pose(T_HAND_CAM.numpy()),
                image_size,
                image_size,
                math.radians(self.config.fov_deg),
                0.01,
                10.0,
            )
        return self._cameras[image_size]

    @property
    def scene(self):
        if self._scene is None:
            self._build()
        return self._scene

    def set_joints(self, q: np.ndarray) -> None:
        """Set the 7 arm joints (fingers half open)."""
        self.scene  # noqa: B018 - builds on first use
        self._robot.set_qpos(np.concatenate([np.asarray(q, dtype=np.float32), [0.02, 0.02]]))

    def hand_pose(self) -> np.ndarray:
        """SAPIEN's ``T_world_hand`` of the current joints (to check the kinematics)."""
        return self._hand.entity_pose.to_transformation_matrix()

    def stage(self, perturbation: Perturbation | None) -> None:
        """Set the scene for an episode: its distractors stand on the table (the last
        episode's leave), its occluder is built; ``None``: the scene alone."""
        import sapien

        self.scene  # noqa: B018 - builds on first use
        self.perturbation = perturbation
        wanted = {} if perturbation is None else {d.object_id: d for d in perturbation.distractors}
        missing = sorted(set(wanted) - set(self._distractors))
        for asset in load_objects(missing, self.asset_root) if missing else []:
            builder = self._scene.create_actor_builder()
            builder.add_visual_from_file(str(asset.mesh_path))
            self._distractors[asset.object_id] = builder.build_kinematic(name=asset.object_id)
        for object_id, entity in self._distractors.items():
            placed = wanted.get(object_id)
            place(entity, sapien.Pose(placed.transform()) if placed else None)
        if self._occluder is not None:
            self._scene.remove_entity(self._occluder)
            self._occluder = None
        occluder = None if perturbation is None else perturbation.occluder
        if occluder is not None:
            self._occluder = build_occluder(self._scene, occluder, self.config.fov_deg)

    def render(self, q: np.ndarray, step: int | None = None, image_size: int | None = None) -> View:
        """The wrist camera's view at joints ``q``: RGB, object mask, depth, OpenCV pose.
        ``step`` ``None`` is the target image, under the scene's own light; ``k`` is current
        image ``k`` (0: the start), under the staged light change and occluder. Sensor noise
        (staged) goes on both. ``image_size``: the camera's resolution for this image (``None``:
        ``config.image_size``)."""
        self.set_joints(q)
        camera = self.camera(image_size or self.config.image_size)
        perturbation = self.perturbation
        light = None if perturbation is None or step is None else perturbation.light
        set_light(self._scene, self._light, light, self._default_light_pose)
        pose = sapien_to_opencv_pose(camera.get_global_pose())
        if self._occluder is not None:
            self._place_occluder(pose, step)
        self._scene.update_render()
        rgb, mask, depth, _ = take_picture(camera, self._object.per_scene_id)
        if perturbation is not None and perturbation.noise is not None:
            image = 0 if step is None else step + 1
            rgb, depth = add_sensor_noise(
                rgb, depth, perturbation.noise, noise_rng(perturbation.seed, image)
            )
        return View(rgb, mask, depth, pose.astype(np.float32))

    def _place_occluder(self, T_world_cam: np.ndarray, step: int | None) -> None:
        import sapien

        point = None if step is None else self.perturbation.occluder.image_point(step)
        if point is None:
            place(self._occluder)
            return
        matrix = occluder_transform(self.perturbation.occluder, point, T_world_cam, self.config.K)
        place(self._occluder, sapien.Pose(matrix))
