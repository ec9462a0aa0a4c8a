"""The Franka Panda with a wrist camera: SAPIEN scene (table, one YCB object) and kinematics
(pytorch-kinematics). Poses are OpenCV-convention camera poses and ``(4, 4)`` transforms in the
robot base frame, which is the world frame here (base at the origin, z up, table top at z = 0).
"""

import math
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from ..geometry import intrinsics_from_fov, rotation_translation_to_transform
from .assets import ObjectAsset
from .scene import View, ensure_render_environment, opencv_to_sapien_pose, take_picture

PANDA_ENV_VAR = "WBVS_PANDA_URDF"
HAND_LINK = "panda_hand"
ARM_JOINTS = 7
# a resting configuration that looks down at the table in front of the robot
HOME_Q = (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785)
# OpenCV wrist camera in the hand frame: looking along the hand's approach axis (+z), mounted
# 6 cm beside the fingers
T_HAND_CAM = rotation_translation_to_transform(torch.eye(3), torch.tensor([0.06, 0.0, 0.02]))


def panda_urdf_path(path: str | os.PathLike | None = None) -> Path:
    """The Panda URDF: ``path``, else ``$WBVS_PANDA_URDF``, else the one in ``pybullet_data``."""
    if path is None and os.environ.get(PANDA_ENV_VAR):
        path = os.environ[PANDA_ENV_VAR]
    if path is None:
        try:
            import pybullet_data
        except ImportError as error:
            raise FileNotFoundError(
                f"no Panda description: pip install pybullet, or set {PANDA_ENV_VAR}"
            ) from error
        path = Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"Panda URDF {path} not found: install pybullet or set {PANDA_ENV_VAR} to a panda.urdf"
        )
    return path


@dataclass
class IKResult:
    """``q`` ``(B, 7)`` joint angles; ``success`` ``(B,)`` within tolerance and joint limits;
    ``position_error`` (m) and ``rotation_error`` (rad) ``(B,)`` of the returned ``q``."""

    q: torch.Tensor
    success: torch.Tensor
    position_error: torch.Tensor
    rotation_error: torch.Tensor


class PandaKinematics:
    """Batched forward and inverse kinematics of the arm up to ``panda_hand``."""

    def __init__(
        self,
        urdf_path: str | os.PathLike | None = None,
        retries: int = 16,
        max_iterations: int = 200,
        position_tolerance: float = 1e-3,
        rotation_tolerance: float = 1e-2,
    ) -> None:
        import pytorch_kinematics as pk

        self.urdf_path = panda_urdf_path(urdf_path)
        self.chain = pk.build_serial_chain_from_urdf(self.urdf_path.read_bytes(), HAND_LINK)
        limits = torch.tensor(self.chain.get_joint_limits(), dtype=torch.float32)
        self.lower, self.upper = limits[0], limits[1]
        self.retries, self.max_iterations = retries, max_iterations
        self.position_tolerance, self.rotation_tolerance = position_tolerance, rotation_tolerance

    def hand_pose(self, q: torch.Tensor) -> torch.Tensor:
        """``T_base_hand`` ``(B, 4, 4)`` for joint angles ``(B, 7)``."""
        return self.chain.forward_kinematics(q.float()).get_matrix()

    def camera_pose(self, q: torch.Tensor) -> torch.Tensor:
        """OpenCV ``T_base_cam`` ``(B, 4, 4)`` of the wrist camera."""
        return self.hand_pose(q) @ T_HAND_CAM

    def solve(self, T_base_hand: torch.Tensor, q_seed: torch.Tensor | None = None) -> IKResult:
        """Joint angles reaching ``T_base_hand`` ``(B, 4, 4)``: retries from ``q_seed`` (if given)
        and random configurations; of the converged solutions, the one nearest ``q_seed``."""
        import pytorch_kinematics as pk

        batch = T_base_hand.shape[0]
        generator = torch.Generator().manual_seed(0)
        retries = self.lower + (self.upper - self.lower) * torch.rand(
            self.retries, ARM_JOINTS, generator=generator
        )
        if q_seed is not None:
            retries = torch.cat([q_seed.float().reshape(-1, ARM_JOINTS)[:1], retries[1:]])
        solver = pk.PseudoInverseIK(
            self.chain,
            pos_tolerance=self.position_tolerance,
            rot_tolerance=self.rotation_tolerance,
            retry_configs=retries,
            joint_limits=torch.stack([self.lower, self.upper], -1),
            max_iterations=self.max_iterations,
            lr=0.5,
            early_stopping_any_converged=True,
        )
        solution = solver.solve(pk.Transform3d(matrix=T_base_hand.float()))
        converged = solution.converged & self._within_limits(solution.solutions)
        reference = (
            q_seed.float().reshape(-1, 1, ARM_JOINTS)
            if q_seed is not None
            else torch.tensor(HOME_Q).view(1, 1, ARM_JOINTS)
        )
        distance = (solution.solutions - reference).norm(dim=-1)
        # prefer converged solutions, then the nearest to the seed, then the smallest error
        score = torch.where(converged, distance, 1e3 + solution.err_pos + solution.err_rot)
        best = score.argmin(dim=1)
        rows = torch.arange(batch)
        return IKResult(
            q=solution.solutions[rows, best],
            success=converged[rows, best],
            position_error=solution.err_pos[rows, best],
            rotation_error=solution.err_rot[rows, best],
        )

    def solve_camera(
        self, T_base_cam: torch.Tensor, q_seed: torch.Tensor | None = None
    ) -> IKResult:
        """IK for a desired OpenCV wrist-camera pose ``(B, 4, 4)``."""
        return self.solve(T_base_cam @ torch.linalg.inv(T_HAND_CAM), q_seed)

    def _within_limits(self, q: torch.Tensor) -> torch.Tensor:
        return ((q >= self.lower - 1e-4) & (q <= self.upper + 1e-4)).all(-1)


@dataclass(frozen=True)
class RobotSceneConfig:
    """The servo scene: camera resolution and field of view, object placement on the table."""

    image_size: int = 64
    fov_deg: float = 45.0
    object_position: tuple[float, float] = (0.55, 0.0)

    @property
    def K(self) -> torch.Tensor:
        return intrinsics_from_fov(math.radians(self.fov_deg), self.image_size, self.image_size)

    def rendered_as(self, render) -> "RobotSceneConfig":
        """The same scene with the wrist camera rendering as ``render`` (a ``RenderConfig``)
        does, so a learned controller sees images like those it was trained on."""
        return replace(self, image_size=render.render_size, fov_deg=render.fov_deg)


class PandaScene:
    """SAPIEN scene: the Panda (kinematic, joints set directly), a table, one YCB object and a
    camera mounted on ``panda_hand``. Built lazily, like ``ObjectRenderer``."""

    def __init__(
        self,
        asset: ObjectAsset,
        config: RobotSceneConfig = RobotSceneConfig(),
        urdf_path: str | os.PathLike | None = None,
    ) -> None:
        self.asset = asset
        self.config = config
        self.urdf_path = panda_urdf_path(urdf_path)
        self._scene = None

    @property
    def T_world_object(self) -> np.ndarray:
        """The object's frame: on the table at ``object_position``, unrotated."""
        transform = np.eye(4, dtype=np.float32)
        transform[:2, 3] = self.config.object_position
        return transform

    def _build(self) -> None:
        ensure_render_environment()
        import sapien

        scene = sapien.Scene()
        scene.set_ambient_light([0.4, 0.4, 0.4])
        scene.add_directional_light([0.3, 0.2, -1.0], [0.7, 0.7, 0.7])
        loader = scene.create_urdf_loader()
        loader.fix_root_link = True
        self._robot = loader.load(str(self.urdf_path))
        builder = scene.create_actor_builder()
        table = sapien.render.RenderMaterial(base_color=[0.55, 0.45, 0.35, 1.0])
        builder.add_box_visual(
            sapien.Pose([0.5, 0.0, -0.025]), half_size=[0.6, 0.8, 0.025], material=table
        )
        builder.build_kinematic(name="table")
        builder = scene.create_actor_builder()
        builder.add_visual_from_file(str(self.asset.mesh_path))
        self._object = builder.build_kinematic(name=self.asset.object_id)
        self._object.set_pose(sapien.Pose(self.T_world_object[:3, 3].tolist()))
        hand = next(link for link in self._robot.get_links() if link.name == HAND_LINK)
        self._hand = hand
        size = self.config.image_size
        self._camera = scene.add_mounted_camera(
            "wrist",
            hand.entity,
            opencv_to_sapien_pose(T_HAND_CAM.numpy()),
            size,
            size,
            math.radians(self.config.fov_deg),
            0.01,
            10.0,
        )
        self._scene = scene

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

    def render(self, q: np.ndarray) -> View:
        """The wrist camera's view at joints ``q``: RGB, object mask, depth, OpenCV pose."""
        self.set_joints(q)
        self._scene.update_render()
        rgb, mask, depth, _ = take_picture(self._camera, self._object.per_scene_id)
        pose = self._camera.get_global_pose().to_transformation_matrix() @ _sapien_to_opencv()
        return View(rgb, mask, depth, pose.astype(np.float32))


def _sapien_to_opencv() -> np.ndarray:
    from .scene import ROTATION_CV_SAPIEN

    transform = np.eye(4)
    transform[:3, :3] = ROTATION_CV_SAPIEN.T
    return transform
