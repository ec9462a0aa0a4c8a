"""Fine stages tried in order on each look."""

import numpy as np

from ...recipe import View
from .base import FineStage, fine_stage
from .features import FeatureStage
from .photometric import PhotometricStage


class StageChain(FineStage):
    """Fine stages tried in order on each look: the first that can act, and does not doubt
    its estimate (a stage's ``doubtful``), does; a doubtful move is kept for when no later
    stage can act. ``settled`` is the acting stage's."""

    def __init__(self, *stages) -> None:
        self.stages = stages
        self.name = "+".join(stage.name for stage in stages)
        self.acting: FineStage | None = None

    def reset(self) -> None:
        for stage in self.stages:
            stage.reset()

    def set_intrinsics(self, K: np.ndarray) -> None:
        for stage in self.stages:
            stage.set_intrinsics(K)

    @property
    def settled(self) -> bool:
        return self.acting is not None and self.acting.settled

    @property
    def local(self) -> bool:
        return self.acting is not None and self.acting.local

    def next_camera_pose(self, current: View, target: View) -> np.ndarray | None:
        fallback = self.acting = None
        for stage in self.stages:
            pose = stage.next_camera_pose(current, target)
            if pose is not None and not stage.doubtful:
                self.acting = stage
                return pose
            if pose is not None and fallback is None:
                fallback = (stage, pose)
        if fallback is None:
            return None
        self.acting, pose = fallback
        return pose


@fine_stage("features+photometric")
def features_then_photometric(K: np.ndarray) -> StageChain:
    """SIFT + depth where the object shows enough texture, photometric servoing elsewhere."""
    return StageChain(FeatureStage(K), PhotometricStage(K))
