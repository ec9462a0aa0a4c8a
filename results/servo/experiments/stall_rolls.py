"""An experiment, not part of the package: after a hybrid's hand-over, until a fine stage has
located the camera, the learned stage's estimate is the mean over ``STALL_ROLLS`` rolled copies
of the current view (the mechanism of ``--rolls``); one estimate before and after.

    STALL_ROLLS=8 python results/servo/experiments/stall_rolls.py servo --controller ours+vs \
        --ckpt $M --episodes ycb6_cns.json --out <folder>

(the arguments after the script's name are ``python -m wbvs_lightning``'s; the folder's
``identity.json`` does not record the patch). Measured in ``results/servo/README.md``, section
"CNS episode 29"; not kept.
"""

import os
import sys

from wbvs_lightning.cli import main
from wbvs_lightning.servo.controllers import HybridController

ROLLS = int(os.environ.get("STALL_ROLLS", "8"))
handed_over = HybridController._handed_over


def rolled_until_located(self, current, target, coarse=None):
    self.coarse.estimator.rolls = 1 if self.located else ROLLS
    try:
        return handed_over(self, current, target, coarse)
    finally:
        self.coarse.estimator.rolls = 1


if __name__ == "__main__":
    HybridController._handed_over = rolled_until_located
    sys.argv = ["wbvs_lightning", *sys.argv[1:]]
    main()
