"""An experiment, not part of the package: a hybrid's first look, taken in full, goes to the
fine stage first (the mechanism of ``--near_start``), and a move of a stage acting on evidence
of its own (SIFT matches, not photometric) is taken however far, where the learned stage's
estimate on that same look points the camera the same way: the two optical axes within twice
the hand-over rotation (20 deg). The idea: on a rolled top view (the CNS protocol) SIFT fixes
the turn about the optical axis that the learned stage guesses for a nearly symmetric object,
and the learned stage the side the camera looks from, which a symmetric object's matches may
mistake (on the first looks of six SAPIEN files, of the 22 features answers over 5 deg off 5
agreed with the learned stage: three 5-9 deg off, and a can on its other side twice, 166 deg,
both stages wrong alike).

    python results/servo/experiments/agree_start.py servo --controller ours+vs --ckpt $M \
        --episodes ycb6_cns.json --masks predicted --segmenter $S --out <folder>

(the arguments after the script's name are ``python -m wbvs_lightning``'s; the folder's
``identity.json`` does not record the patch). Measured in ``results/servo/history.md``; not
kept.
"""

import math
import sys

import numpy as np

from wbvs_lightning.cli import main
from wbvs_lightning.servo import controllers
from wbvs_lightning.servo.controllers import FALLBACK_LIMIT, HybridController, _reduced

reset = HybridController.reset


def viewing_angle_deg(T_world_a: np.ndarray, T_world_b: np.ndarray) -> float:
    """The angle (deg) between two cameras' optical axes (OpenCV ``+z``)."""
    cosine = float(np.asarray(T_world_a)[:3, 2] @ np.asarray(T_world_b)[:3, 2])
    return math.degrees(math.acos(min(max(cosine, -1.0), 1.0)))


def reset_with_a_full_first_look(self) -> None:
    reset(self)
    self.first_look = True


def agreeing_start(self, current, target):
    if _reduced(current, target):
        return None
    fine = self._fine(current, target)
    if fine is not None and not self.fine.local:
        coarse = self.coarse.command(current, target)
        limit = FALLBACK_LIMIT * self.handover_deg
        if coarse is not None and viewing_angle_deg(fine.T_world_cam, coarse.T_world_cam) < limit:
            self.handed_over = self.located = True
            return fine
    self.fine.reset()
    return None


if __name__ == "__main__":
    controllers.HybridController.reset = reset_with_a_full_first_look
    controllers.HybridController._near_start = agreeing_start
    sys.argv = ["wbvs_lightning", *sys.argv[1:]]
    main()
