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
from ..recipe import View
from .assets import AssetError, ObjectAsset, load_objects
from .scene import (
    ensure_render_environment,
    light_frame,
    opencv_to_sapien_pose,
    place,
    sapien_to_opencv_pose,
    take_picture,
)
from .world import (
    SCENE_AMBIENT,
    SCENE_DIRECTIONAL,
    SCENE_LIGHT_DIRECTION,
    LightChange,
    Occluder,
    Perturbation,
    add_sensor_noise,
    noise_rng,
    occluder_transform,
)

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
        try:
            with contextlib.redirect_stderr(io.StringIO()):
                chain = pk.build_serial_chain_from_urdf(self.urdf_path.read_bytes(), HAND_LINK)
        except Exception as error:  # pytorch-kinematics raises many kinds for a foreign URDF
            raise AssetError(
                f"{self.urdf_path} is not a URDF of the Panda with the link {HAND_LINK!r} "
                f"({type(error).__name__}: {error}); point {PANDA_ENV_VAR} at a panda.urdf"
            ) from None
        self.chain = chain
        limits = torch.tensor(self.chain.get_joint_limits(), dtype=torch.float32)
        self.lower, self.upper = limits[0], limits[1]
        self.retries, self.max_iterations = retries, max_iterations
        self.position_tolerance, self.rotation_tolerance = position_tolerance, rotation_tolerance
        self._joint_offsets, self._fixed_after = _serial_offsets(self.chain)

    def hand_pose(self, q: torch.Tensor) -> torch.Tensor:
        """``T_base_hand`` ``(B, 4, 4)`` for joint angles ``(B, 7)``."""
        return self.chain.forward_kinematics(q.float()).get_matrix()

    def camera_pose(self, q: torch.Tensor | np.ndarray) -> torch.Tensor | np.ndarray:
        """OpenCV ``T_base_cam`` ``(..., 4, 4)`` of the wrist camera at joints ``(..., 7)``: a
        float32 tensor for a tensor (pytorch-kinematics), float64 numpy for an array (the
        loop's fast path, ``hand_pose_and_jacobian``)."""
        if isinstance(q, np.ndarray):
            return self.hand_pose_and_jacobian(q)[0] @ T_HAND_CAM.double().numpy()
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
        retries = self._random_configurations(self.retries)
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
        """``T_base_hand`` ``(..., 4, 4)`` and the geometric Jacobian ``(..., 6, 7)`` (rows:
        linear, then angular velocity of the hand in the base frame) of joint vectors
        ``(..., 7)``, in float64 numpy: the fast path of ``solve_camera_local``."""
        q = np.asarray(q, dtype=np.float64)
        batch = q.shape[:-1]
        cosines, sines = np.cos(q), np.sin(q)
        transform = np.broadcast_to(np.eye(4), (*batch, 4, 4))
        origins, axes = np.empty((*batch, 3, ARM_JOINTS)), np.empty((*batch, 3, ARM_JOINTS))
        for joint, offset in enumerate(self._joint_offsets):
            transform = transform @ offset
            origins[..., joint] = transform[..., :3, 3]
            axes[..., joint] = transform[..., :3, 2]  # every Panda joint turns about its local z
            # times Rz(q): only the first two columns turn
            c, s = cosines[..., joint, None], sines[..., joint, None]
            x, y = transform[..., :, 0], transform[..., :, 1]
            transform[..., :, 0], transform[..., :, 1] = c * x + s * y, c * y - s * x
        transform = transform @ self._fixed_after
        lever = transform[..., :3, 3:] - origins
        (ax, ay, az), (lx, ly, lz) = (
            (axes[..., i, :] for i in range(3)),
            (lever[..., i, :] for i in range(3)),
        )
        linear = np.stack([ay * lz - az * ly, az * lx - ax * lz, ax * ly - ay * lx], -2)
        return transform, np.concatenate([linear, axes], -2)

    def solve_camera_local(
        self,
        T_base_cam: np.ndarray,
        q_seed: np.ndarray,
        max_iterations: int = 100,
        damping: float = 1e-3,
        groups_last: bool = False,
    ) -> tuple[np.ndarray, np.ndarray | bool]:
        """Damped least-squares IK for camera poses ``(..., 4, 4)`` from ``q_seed`` ``(..., 7)``
        (broadcast against each other), staying on each seed's branch (the joints clamped to
        their limits after every step): returns ``q`` ``(..., 7)`` and whether each reaches its
        pose within the solver's tolerances (a bool for one pose). Iterates to 1/100 of them,
        so that servo steps far below the tolerances are still taken; with ``groups_last``, the
        problems along the last batch axis (restarts of one pose) stop once one reaches the
        tolerances."""
        goal = np.asarray(T_base_cam, dtype=np.float64) @ self._hand_cam_inverse
        q = np.asarray(q_seed, dtype=np.float64)
        shape = np.broadcast_shapes(goal.shape[:-2], q.shape[:-1])
        goal = np.broadcast_to(goal, (*shape, 4, 4)).reshape(-1, 4, 4)
        q = np.broadcast_to(q, (*shape, ARM_JOINTS)).reshape(-1, ARM_JOINTS)
        group = np.arange(len(q)) // shape[-1] if groups_last and shape else None
        q, reached = self._damped_least_squares(goal, q, max_iterations, damping, group)
        if not shape:
            return q[0], bool(reached[0])
        return q.reshape(*shape, ARM_JOINTS), reached.reshape(shape)

    def _damped_least_squares(
        self,
        goal: np.ndarray,
        q: np.ndarray,
        max_iterations: int,
        damping: float,
        group: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Hand poses ``goal`` ``(B, 4, 4)`` from ``q`` ``(B, 7)``; a problem stops at 1/100 of
        the tolerances, and every problem of its ``group`` ``(B,)`` once one reaches them."""
        lower, upper = self.lower.double().numpy(), self.upper.double().numpy()
        q = np.clip(q, lower, upper)
        tolerance = np.array([self.position_tolerance, self.rotation_tolerance])
        active = np.ones(len(q), dtype=bool)
        reached = np.zeros(len(q), dtype=bool)  # of each q as last checked, which is its final
        for iteration in range(max_iterations + 1):
            hand, jacobian = self.hand_pose_and_jacobian(q[active])
            error = _pose_error(goal[active], hand)
            norms = np.stack(
                [np.linalg.norm(error[:, :3], axis=-1), np.linalg.norm(error[:, 3:], axis=-1)], -1
            )
            indices = np.flatnonzero(active)
            reached[indices] = (norms < tolerance).all(-1)
            if group is not None:
                active[np.isin(group, np.unique(group[indices[reached[indices]]]))] = False
            active[indices[(norms < 0.01 * tolerance).all(-1)]] = False
            moving = active[indices]
            if not moving.any() or iteration == max_iterations:
                break
            jacobian, error = jacobian[moving], error[moving]
            normal = jacobian @ jacobian.transpose(0, 2, 1) + damping * np.eye(6)
            step = jacobian.transpose(0, 2, 1) @ np.linalg.solve(normal, error[..., None])
            q[active] = np.clip(q[active] + step[..., 0], lower, upper)
        return q, reached

    def solve_camera_restarting(
        self, T_base_cam: np.ndarray, q_seed: np.ndarray, retries: int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``solve_camera_local`` for poses ``(N, 4, 4)`` from ``q_seed`` ``(7,)`` and from
        ``retries`` (default ``self.retries``) fixed random configurations at once, a pose's
        restarts stopping once one reaches it: per pose the reaching solution nearest ``q_seed``
        ``(N, 7)`` and whether there is one ``(N,)``."""
        random = self._random_configurations(retries or self.retries).double().numpy()
        seeds = np.concatenate([np.asarray(q_seed, np.float64)[None], random])
        poses = np.asarray(T_base_cam, dtype=np.float64)
        solutions, reached = self.solve_camera_local(poses[:, None], seeds[None], groups_last=True)
        distance = np.where(reached, np.linalg.norm(solutions - seeds[0], axis=-1), np.inf)
        best = distance.argmin(-1)
        rows = np.arange(len(poses))
        return solutions[rows, best], reached[rows, best]

    def _random_configurations(self, count: int) -> torch.Tensor:
        """``(count, 7)`` joint vectors inside the limits, the same ones at every call."""
        generator = torch.Generator().manual_seed(0)
        return self.lower + (self.upper - self.lower) * torch.rand(
            count, ARM_JOINTS, generator=generator
        )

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


def _pose_error(goal: np.ndarray, hand: np.ndarray) -> np.ndarray:
    """``(B, 6)``: position error (m), then the rotation vector (rad) from ``hand`` to ``goal``,
    both ``(B, 4, 4)`` in the base frame."""
    rotation = _rotation_vectors(goal[:, :3, :3] @ hand[:, :3, :3].transpose(0, 2, 1))
    return np.concatenate([goal[:, :3, 3] - hand[:, :3, 3], rotation], -1)


def _rotation_vectors(rotation: np.ndarray) -> np.ndarray:
    """Axis times angle ``(B, 3)`` of ``(B, 3, 3)`` rotations (float64 numpy)."""
    trace = np.trace(rotation, axis1=-2, axis2=-1)
    angle = np.arccos(np.clip((trace - 1) / 2, -1.0, 1.0))
    antisymmetric = np.stack(
        [
            rotation[:, 2, 1] - rotation[:, 1, 2],
            rotation[:, 0, 2] - rotation[:, 2, 0],
            rotation[:, 1, 0] - rotation[:, 0, 1],
        ],
        -1,
    )  # 2 sin(angle) axis
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(angle < 1e-6, 0.5, angle / (2 * np.sin(angle)))
    vectors = antisymmetric * scale[:, None]
    for row in np.flatnonzero(angle > math.pi - 1e-4):  # the antisymmetric part vanishes
        column = int(np.argmax(np.diag(rotation[row])))
        axis = (rotation[row, :, column] + np.eye(3)[column]) / math.sqrt(
            2 * (1 + rotation[row, column, column])
        )
        vectors[row] = axis * angle[row]
    return vectors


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
        """The object's frame: on the table at ``object_position``, unrotated."""
        transform = np.eye(4, dtype=np.float32)
        transform[:2, 3] = self.config.object_position
        return transform

    def _build(self) -> None:
        ensure_render_environment()
        import sapien

        scene = sapien.Scene()
        self._light = scene.add_directional_light(SCENE_LIGHT_DIRECTION, [SCENE_DIRECTIONAL] * 3)
        self._default_light_pose = self._light.entity.pose
        scene.set_ambient_light([SCENE_AMBIENT] * 3)
        self._distractors: dict[str, object] = {}  # object id -> entity, built once, parked
        self._occluder = None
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


def set_light(scene, light, change: LightChange | None, default_pose) -> None:
    """Light a scene with its one directional ``light``: the scene's own (``SCENE_AMBIENT``,
    ``SCENE_DIRECTIONAL``, the entity at ``default_pose``) where ``change`` is ``None``, else
    the changed light's ambient, colour and direction."""
    import sapien

    if change is None:
        scene.set_ambient_light([SCENE_AMBIENT] * 3)
        light.set_color([SCENE_DIRECTIONAL] * 3)
        light.entity.set_pose(default_pose)
        return
    ambient, directional = change.colors()
    scene.set_ambient_light(ambient.tolist())
    light.set_color(directional.tolist())
    light.entity.set_pose(sapien.Pose(light_frame(np.asarray(change.direction))))


def build_occluder(scene, occluder: Occluder, fov_deg: float):
    """A kinematic entity of the occluder's shape and size (its thickness along the image's
    axes; a capsule and a box are three and two times as long, along their x axis)."""
    import sapien

    size = occluder.size_m(fov_deg)
    material = sapien.render.RenderMaterial(base_color=[*occluder.color, 1.0])
    builder = scene.create_actor_builder()
    if occluder.shape == "capsule":
        builder.add_capsule_visual(radius=size / 2, half_length=size, material=material)
    elif occluder.shape == "box":
        builder.add_box_visual(half_size=[size, size / 2, size / 4], material=material)
    else:
        builder.add_sphere_visual(radius=size / 2, material=material)
    entity = builder.build_kinematic(name="occluder")
    place(entity)
    return entity
