"""Fine stages: classical visual servoing on the full wrist-camera views (RGB, mask, depth).

Each stage maps the current and the target view to the camera pose to move to next (OpenCV
camera, world frame), or ``None`` when it cannot see enough to act; a hybrid controller then
falls back to its coarse stage. Pixel centres follow ``geometry.camera`` (``+0.5``); OpenCV
keypoints sit on integer centres and are shifted once, in ``matching.sift_keypoints``.

- ``FeatureStage``: SIFT matches on the object, back-projected with both depth images, aligned
  in 3D by RANSAC + Kabsch and refined on the reprojection error jointly with the object's depth
  surface (``alignment.joint_alignment``; position-based servoing on matched points; ``ours+vs``
  ships it).
- ``PhotometricStage``: photometric direct visual servoing (Collewet and Marchand 2011): the
  error is the intensity difference on the object's region, the interaction matrix comes from
  image gradients and depth, and each look takes one Levenberg-Marquardt step.
- ``IBVSStage``: the paper's IBVS baseline, SIFT matches filtered by a RANSAC homography and
  ``v = -gain L^+ e`` at a constant depth.
- ``StageChain``: stages tried in order; ``PolishingChain`` (``features+photometric``): the
  features stage, the photometric stage where it cannot act, doubts itself, or would stop where
  the image disagrees under the target's light.

One module a job: ``base`` (the interface, the registry, ``TargetCache``), ``matching`` (SIFT),
``alignment`` (the joint pose refinement), one module a stage, and ``chain``. The depth and
camera geometry they share is ``geometry.depth``.
"""

from .alignment import joint_alignment
from .base import FINE_STAGES, FineStage, TargetCache, fine_stage, move_in_camera, object_distance
from .chain import PolishingChain, StageChain, features_then_photometric
from .features import FeatureStage
from .ibvs import IBVSStage
from .matching import SiftMatcher
from .photometric import PhotometricStage

__all__ = [
    "FINE_STAGES",
    "FeatureStage",
    "FineStage",
    "IBVSStage",
    "PhotometricStage",
    "PolishingChain",
    "SiftMatcher",
    "StageChain",
    "TargetCache",
    "features_then_photometric",
    "fine_stage",
    "joint_alignment",
    "move_in_camera",
    "object_distance",
]
