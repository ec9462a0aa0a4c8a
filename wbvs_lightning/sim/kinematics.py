"""The Franka Panda's kinematics (pytorch-kinematics on its URDF): forward kinematics of the hand
and the wrist camera, and IK by damped least squares with random restarts. No SAPIEN here.
Poses are OpenCV-convention camera poses and ``(4, 4)`` transforms in the robot base frame,
which is the world frame (base at the origin, z up, table top at z = 0).
"""

import contextlib
import io
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..geometry import rotation_translation_to_transform
from .assets import AssetError

PANDA_ENV_VAR = "WBVS_PANDA_URDF"
HAND_LINK = "panda_hand"
ARM_JOINTS = 7
# a resting configuration that looks down at the table in front of the robot
HOME_Q = (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785)
# OpenCV wrist camera in the hand frame: looking along the hand's approach axis (+z), mounted
# 6 cm beside the fingers
CAMERA_IN_HAND_M = (0.06, 0.0, 0.02)
T_HAND_CAM = rotation_translation_to_transform(torch.eye(3), torch.tensor(CAMERA_IN_HAND_M))
T_CAM_HAND = np.linalg.inv(T_HAND_CAM.double().numpy())
# the hand's points that must stay clear of the table (hand frame, m): the wrist camera and the
# tips of the two open fingers
HAND_CLEARANCE_POINTS = np.array([CAMERA_IN_HAND_M, [0.0, 0.04, 0.1034], [0.0, -0.04, 0.1034]])


def lowest_hand_height(T_base_cam: np.ndarray) -> np.ndarray:
    """The height (m, base z; the table top at 0) of the lowest of ``HAND_CLEARANCE_POINTS``
    with the wrist camera at ``T_base_cam`` ``(..., 4, 4)``: ``(...)``."""
    T_base_hand = np.asarray(T_base_cam, np.float64) @ T_CAM_HAND
    heights = T_base_hand[..., 2:3, :3] @ HAND_CLEARANCE_POINTS.T + T_base_hand[..., 2:3, 3:]
    return heights[..., 0, :].min(-1)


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
        goal = np.asarray(T_base_cam, dtype=np.float64) @ T_CAM_HAND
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
