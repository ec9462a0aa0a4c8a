"""A diagnostic, not part of the package: the learned stage's first coarse estimate (SAPIEN,
simulator masks, the look at the model's size, light matched as in the loop) from the
current view as it is, against the same from the copy of its centred view rolled about the
virtual camera's axis (``--rolls``' mechanism, ``ROLLS`` copies) that agrees best with the
target's centred view: the grey levels' normalised cross-correlation over both masks. The
idea: a rolled top view (the CNS protocol) becomes a small turn the model knows.

    python results/servo/experiments/roll_search.py $M ycb6_cns.json,ycb6.json > <file>.txt

prints per episode the rotation error (deg) of both estimates, the picked roll and its NCC
(against the unrolled copy's), then per file the median errors and the count over 30 deg.
Measured in ``results/servo/history.md``; not kept.
"""

import math
import sys
from collections import defaultdict
from dataclasses import replace

import numpy as np
import torch

from wbvs_lightning.servo.controllers import make_controller, view_intrinsics
from wbvs_lightning.servo.episodes import load_episodes, resolve_episodes_path
from wbvs_lightning.servo.fine import object_distance
from wbvs_lightning.servo.metrics import pose_errors
from wbvs_lightning.sim.worlds import world_per_object
from wbvs_lightning.views import match_light_medians

ROLLS = 72


def correlations(rolled: dict, target: dict) -> np.ndarray:
    """NCC of each rolled copy's grey levels with the target's, over the union of masks."""
    grey, target_grey = rolled["image"].mean(1).flatten(1), target["image"].mean(1)[0].flatten()
    masks, target_mask = rolled["mask"].flatten(1), target["mask"][0].flatten()
    scores = []
    for copy, mask in zip(grey, masks, strict=True):
        a, b = copy[mask | target_mask], target_grey[mask | target_mask]
        a, b = a - a.mean(), b - b.mean()
        scores.append(float(a @ b / (a.norm() * b.norm() + 1e-9)))
    return np.array(scores)


def main(checkpoint: str, files: list[str]) -> None:
    errors = defaultdict(list)
    for name in files:
        episodes, scene_config = load_episodes(resolve_episodes_path(name), None)
        world_of = world_per_object("sapien", scene_config, None)
        learned = make_controller("ours", checkpoint, K=scene_config.K.numpy())
        learned.set_intrinsics(scene_config.K.numpy())
        estimator = learned.estimator
        for episode in episodes:
            scene = world_of(episode.object_id)
            scene.stage(episode.perturbation)
            target = scene.render(np.asarray(episode.q_target))
            current = scene.render(np.asarray(episode.q_start), 0, learned.look_size())
            rgb = match_light_medians(
                current.rgb[None], current.mask[None], learned.target_light(target)
            )
            current = replace(current, rgb=rgb[0])
            K = view_intrinsics(learned.K, current, target)
            rolled = learned._prepare(current, K, ROLLS)
            prepared_target = learned.prepared_target(target)
            scores = correlations(rolled, prepared_target)
            best = int(np.argmax(scores))
            both = {key: value[[0, best]] for key, value in rolled.items()}
            targets = {key: value.repeat_interleave(2, 0) for key, value in prepared_target.items()}
            distance = torch.full((2,), object_distance(current), dtype=torch.float64)
            pose = estimator.pose_between(both, targets)
            T_cur_tar = estimator.transform_between(pose, both, targets, distance)
            T_world_cam = torch.from_numpy(current.T_world_cam).double()
            T_target = torch.from_numpy(np.asarray(target.T_world_cam, np.float64))[None]
            unrolled, picked = (
                math.degrees(float(pose_errors((T_world_cam @ T)[None], T_target)[0][0]))
                for T in T_cur_tar
            )
            errors[name].append((unrolled, picked))
            print(
                f"{name} {episode.id} {episode.object_id} unrolled {unrolled:.1f} "
                f"picked {picked:.1f} (roll {best * 360 / ROLLS:.0f} deg, NCC {scores[best]:.2f}"
                f" against {scores[0]:.2f})",
                flush=True,
            )
    for name, pairs in errors.items():
        a = np.array(pairs)
        print(
            f"{name}: median unrolled {np.median(a[:, 0]):.1f} picked {np.median(a[:, 1]):.1f};"
            f" over 30 deg {(a[:, 0] > 30).sum()} -> {(a[:, 1] > 30).sum()} of {len(a)}"
        )


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2].split(","))
