"""Fine stages tried in order on each look."""

import numpy as np

from ...recipe import View
from ..metrics import appearance_agreement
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


class PolishingChain(StageChain):
    """A features stage, then a photometric stage where it cannot act or doubts itself (a
    ``StageChain``), the photometric stage also polishing: where the features stage would stop
    (``settled``, its move ``small``) but the object's appearance agrees with the target's below
    ``polish_below_ncc`` (``metrics.appearance_agreement``) and the photometric cost of that
    look is below ``polish_cost`` (the light is the target's: brightness constancy holds), the
    photometric stage acts from that look on while it can, and its settled small move may end
    the episode. The matches of a small or plain object can leave its turn about the optical
    axis a degree off (a mustard bottle from above stopped 1.6 deg off, its image agreement
    0.89), where every pixel of its region pins it; under a changed light the photometric
    optimum is biased (an end 0.02 deg off was walked 1.2 deg away), hence the cost gate."""

    def __init__(
        self,
        features: FeatureStage,
        photometric: PhotometricStage,
        polish_below_ncc: float = 0.95,
        polish_cost: float = 0.02,
    ) -> None:
        super().__init__(features, photometric)
        self.features, self.photometric = features, photometric
        self.polish_below_ncc, self.polish_cost = polish_below_ncc, polish_cost
        self.polishing = False

    def reset(self) -> None:
        super().reset()
        self.polishing = False

    def next_camera_pose(self, current: View, target: View) -> np.ndarray | None:
        if self.polishing:
            pose = self.photometric.next_camera_pose(current, target)
            if pose is not None:
                self.acting = self.photometric
                return pose
            self.polishing = False
        pose = super().next_camera_pose(current, target)
        if pose is None or not self._polishes(current, target):
            return pose
        self.photometric.reset()
        polish = self.photometric.next_camera_pose(current, target)
        if polish is None:
            return pose
        self.polishing, self.acting = True, self.photometric
        return polish

    def _polishes(self, current: View, target: View) -> bool:
        """Whether the features stage would stop on this look while the image disagrees, and
        the photometric stage can act on it under the target's light."""
        features = self.features
        if self.acting is not features or not (features.settled and features.small):
            return False
        agreement = appearance_agreement(current.rgb, current.mask, target.rgb, target.mask)
        if agreement >= self.polish_below_ncc:
            return False
        cost = self.photometric.cost(current, target)
        return cost is not None and cost < self.polish_cost


@fine_stage("features+photometric")
def features_then_photometric(K: np.ndarray) -> PolishingChain:
    """SIFT + depth where the object shows enough texture, photometric servoing elsewhere and
    to polish the features stage's end where the image disagrees."""
    return PolishingChain(FeatureStage(K), PhotometricStage(K))
