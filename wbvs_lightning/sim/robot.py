"""The Franka Panda with a wrist camera: SAPIEN scene (table, one YCB object) and kinematics
(pytorch-kinematics). Poses are OpenCV-convention camera poses and ``(4, 4)`` transforms in the
robot base frame, which is the world frame here (base at the origin, z up, table top at z = 0).
"""

import contextlib
import io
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
        # its URDF parser writes a line per tag it does not use (the Panda's collision materials)
        with contextlib.redirect_stderr(io.StringIO()):
            self.chain = pk.build_serial_chain_from_urdf(self.urdf_path.read_bytes(), HAND_LINK)
        limits = torch.tensor(self.chain.get_joint_limits(), dtype=torch.float32)
        self.lower, self.upper = limits[0], limits[1]
        self.retries, self.max_iterations = retries, max_iterations
        self.position_tolerance, self.rotation_tolerance = position_tolerance, rotation_tolerance
        self._joint_offsets, self._fixed_after = _serial_offsets(self.chain)

    def hand_pose(self, q: torch.Tensor) -> torch.Tensor:
        """``T_base_hand`` ``(B, 4, 4)`` for joint angles ``(B, 7)``."""
        return self.chain.forward_kinematics(q.float()).get_matrix()

    def camera_pose(self, q: torch.Tensor) -> torch.Tensor:
        """OpenCV ``T_base_cam`` ``(B, 4, 4)`` of the wrist camera."""
        return self.hand_pose(q) @ T_HAND_CAM

    def solve(self, T_base_hand: torch.Tensor, q_seed: torch.Tensor | None = None) -> IKResult:
        """Joint angles reaching ``T_base_hand`` ``(B, 4, 4)``: retries from ``q_seed`` (if given)
        and random configurations; of the converged solutions, the one nearest ``q_seed``.
        A pose whose solve breaks down (a singular system inside the solver) is reported as
        unreachable, not raised."""
        try:
            return self._solve(T_base_hand, q_seed)
        except torch.linalg.LinAlgError:
            if len(T_base_hand) == 1:
                q = torch.tensor(HOME_Q) if q_seed is None else q_seed.float().reshape(-1)[:7]
                inf = torch.tensor([math.inf])
                return IKResult(q[None].clone(), torch.tensor([False]), inf, inf.clone())
            parts = [self.solve(pose[None], q_seed) for pose in T_base_hand]
            return IKResult(
                *(torch.cat([getattr(p, f) for p in parts]) for f in IKResult.__dataclass_fields__)
            )

    def _solve(self, T_base_hand: torch.Tensor, q_seed: torch.Tensor | None) -> IKResult:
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
        converged = solution.converged & self.within_limits(solution.solutions)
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

    def hand_pose_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``T_base_hand`` ``(4, 4)`` and the geometric Jacobian ``(6, 7)`` (rows: linear, then
        angular velocity of the hand in the base frame) of one joint vector ``(7,)``, in float64
        numpy: the fast path of ``solve_camera_local``."""
        transform = np.eye(4)
        origins, axes = [], []
        for offset, angle in zip(self._joint_offsets, q, strict=True):
            transform = transform @ offset
            origins.append(transform[:3, 3].copy())
            axes.append(transform[:3, 2].copy())  # every Panda joint turns about its local z
            c, s = math.cos(angle), math.sin(angle)
            transform = transform @ np.array(
                [[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=np.float64
            )
        transform = transform @ self._fixed_after
        axes_array = np.array(axes)
        linear = np.cross(axes_array, transform[:3, 3] - np.array(origins))
        return transform, np.concatenate([linear.T, axes_array.T])

    def solve_camera_local(
        self,
        T_base_cam: np.ndarray,
        q_seed: np.ndarray,
        max_iterations: int = 100,
        damping: float = 1e-3,
    ) -> tuple[np.ndarray, bool]:
        """Damped least-squares IK for one camera pose ``(4, 4)`` from ``q_seed`` ``(7,)``,
        staying on the seed's branch (the joints clamped to their limits after every step):
        returns ``q`` and whether it reaches the pose within the solver's tolerances. Iterates
        to 1/100 of them, so that servo steps far below the tolerances are still taken."""
        goal = np.asarray(T_base_cam, dtype=np.float64) @ self._hand_cam_inverse
        lower, upper = self.lower.double().numpy(), self.upper.double().numpy()
        q = np.clip(np.asarray(q_seed, dtype=np.float64), lower, upper)
        for _ in range(max_iterations):
            hand, jacobian = self.hand_pose_and_jacobian(q)
            error = np.concatenate(
                [goal[:3, 3] - hand[:3, 3], _rotation_vector(goal[:3, :3] @ hand[:3, :3].T)]
            )
            position_error, rotation_error = np.linalg.norm(error[:3]), np.linalg.norm(error[3:])
            if (
                position_error < 0.01 * self.position_tolerance
                and rotation_error < 0.01 * self.rotation_tolerance
            ):
                break
            step = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + damping * np.eye(6), error)
            q = np.clip(q + step, lower, upper)
        hand, _ = self.hand_pose_and_jacobian(q)
        position_error = np.linalg.norm(goal[:3, 3] - hand[:3, 3])
        rotation_error = np.linalg.norm(_rotation_vector(goal[:3, :3] @ hand[:3, :3].T))
        reached = (
            position_error < self.position_tolerance and rotation_error < self.rotation_tolerance
        )
        return q, bool(reached)

    @property
    def _hand_cam_inverse(self) -> np.ndarray:
        return np.linalg.inv(T_HAND_CAM.double().numpy())

    def within_limits(self, q: torch.Tensor) -> torch.Tensor:
        """``(B,)`` whether each of the ``(B, 7)`` joint vectors is inside the limits."""
        return ((q >= self.lower - 1e-4) & (q <= self.upper + 1e-4)).all(-1)


def _serial_offsets(chain) -> tuple[list[np.ndarray], np.ndarray]:
    """The chain as ``T = O_1 Rz(q_1) ... O_7 Rz(q_7) F``: the fixed transform before each
    revolute joint (its parents' fixed joints folded in) and the fixed one after the last."""
    offsets, pending = [], np.eye(4)
    for frame in chain._serial_frames:
        for part in (frame.joint.offset, frame.link.offset):
            if part is not None:
                pending = pending @ part.get_matrix()[0].double().numpy()
        if frame.joint.joint_type == "revolute":
            if not np.allclose(frame.joint.axis.numpy(), [0, 0, 1]):
                raise ValueError(f"joint of {frame.name} does not turn about z")
            offsets.append(pending)
            pending = np.eye(4)
    return offsets, pending


def _rotation_vector(rotation: np.ndarray) -> np.ndarray:
    """Axis times angle ``(3,)`` of a ``(3, 3)`` rotation (float64 numpy)."""
    angle = math.acos(float(np.clip((np.trace(rotation) - 1) / 2, -1.0, 1.0)))
    axis = np.array(
        [
            rotation[2, 1] - rotation[1, 2],
            rotation[0, 2] - rotation[2, 0],
            rotation[1, 0] - rotation[0, 1],
        ]
    )
    if angle < 1e-6:
        return 0.5 * axis
    if angle > math.pi - 1e-4:  # near pi the antisymmetric part vanishes: use the diagonal
        column = int(np.argmax(np.diag(rotation)))
        axis = (rotation[:, column] + np.eye(3)[column]) / math.sqrt(
            2 * (1 + rotation[column, column])
        )
        return axis * angle
    return axis * angle / (2 * math.sin(angle))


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

    def with_image_size(self, image_size: int | None) -> "RobotSceneConfig":
        return self if image_size is None else replace(self, image_size=image_size)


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
        if not self.config.render_robot:
            for link in self._robot.get_links():
                for component in link.entity.components:
                    if isinstance(component, sapien.render.RenderBodyComponent):
                        component.disable()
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
