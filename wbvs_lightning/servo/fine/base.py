"""The fine stages' common ground: the interface, the registry by name, and a per-target cache."""

from collections.abc import Callable

import numpy as np
import torch

from ...recipe import View

# name -> factory of a fine stage from the camera's K; filled by @fine_stage where each is defined
FINE_STAGES: dict[str, Callable[[np.ndarray], "FineStage"]] = {}


def fine_stage(name: str):
    """Register a fine stage (a class or factory taking ``K``) under ``name``."""

    def register(factory):
        FINE_STAGES[name] = factory
        return factory

    return register


def object_distance(view: View) -> float | None:
    """Median depth (m) of the visible object where the depth is valid (> 0), or ``None`` if
    it is not seen with depth."""
    depth = view.depth[view.mask]
    depth = depth[depth > 0]
    return float(np.median(depth)) if len(depth) else None


def move_in_camera(current: View, T_cur_next: torch.Tensor) -> np.ndarray:
    """``T_world_next`` (float32 numpy) from a move ``T_cur_next`` in the current camera frame."""
    return (torch.from_numpy(current.T_world_cam).double() @ T_cur_next.double()).float().numpy()


class FineStage:
    """A fine stage: ``next_camera_pose`` from the current and the target view, or ``None``."""

    name = "fine"
    settled = True  # whether a small move of this stage's may end the episode
    doubtful = False  # whether the stage distrusts its last move (a chain then tries the next)
    # whether its move is a linearisation that holds only near the target, with no evidence of
    # how far that is (a hybrid then lets it act only where the camera is known to be near)
    local = False
    K: np.ndarray  # the (3, 3) camera matrix it believes

    def reset(self) -> None:
        """Forget the last episode."""

    def set_intrinsics(self, K: np.ndarray) -> None:
        self.K = np.asarray(K, dtype=np.float64)

    def next_camera_pose(self, current: View, target: View) -> np.ndarray | None:
        raise NotImplementedError


class TargetCache:
    """One value per target view: the target stays the same object for a whole episode."""

    def __init__(self, make) -> None:
        self.make, self.key, self.value = make, None, None

    def __call__(self, view: View):
        if self.key is not view:
            self.key, self.value = view, self.make(view)
        return self.value

    def clear(self) -> None:
        """Forget the value (it depended on something else that changed, e.g. ``K``)."""
        self.key = self.value = None
