"""A diagnostic, not part of the package: on each episode's first look (SAPIEN, simulator
masks), the features stage's move (the look in full) and the learned stage's (the look at the
model's size), each one's rotation error (deg) to the target camera, and the angle between the
two commanded cameras' optical axes (``agree_start.py``'s test).

    python results/servo/experiments/first_look_agreement.py $M ycb6_cns.json,ycb6.json > <file>.txt

prints a line an episode, then how many features answers there were, how many lay within 5 deg
of the target, and which of the others the learned stage agreed with (axes within 20 deg).
Measured in ``results/servo/history.md`` ("Agreeing starts").
"""

import math
import sys

import numpy as np
import torch
from agree_start import viewing_angle_deg

from wbvs_lightning.servo.controllers import make_controller
from wbvs_lightning.servo.episodes import load_episodes, resolve_episodes_path
from wbvs_lightning.servo.fine import FINE_STAGES
from wbvs_lightning.servo.metrics import pose_errors
from wbvs_lightning.sim.worlds import world_per_object

AGREE_DEG, NEAR_DEG = 20.0, 5.0


def rotation_error_deg(T_world_a: np.ndarray, T_world_b: np.ndarray) -> float:
    a, b = (torch.from_numpy(np.asarray(T, np.float64))[None] for T in (T_world_a, T_world_b))
    return math.degrees(float(pose_errors(a, b)[0][0]))


def main(checkpoint: str, files: list[str]) -> None:
    answers, wrong_agreeing, looks = [], [], 0
    for name in files:
        episodes, scene_config = load_episodes(resolve_episodes_path(name), None)
        world_of = world_per_object("sapien", scene_config, None)
        K = scene_config.K.numpy()
        learned = make_controller("ours", checkpoint, K=K)
        learned.set_intrinsics(K)
        features = FINE_STAGES["features"](K)
        for episode in episodes:
            scene = world_of(episode.object_id)
            scene.stage(episode.perturbation)
            target = scene.render(np.asarray(episode.q_target))
            reduced = scene.render(np.asarray(episode.q_start), 0, learned.look_size())
            full = scene.render(np.asarray(episode.q_start), 0)
            looks += 1
            coarse = learned.command(reduced, target)
            features.reset()
            fine = features.next_camera_pose(full, target)
            if fine is None or coarse is None:
                print(f"{name} {episode.id} {episode.object_id} no features answer", flush=True)
                continue
            fine_error = rotation_error_deg(fine, target.T_world_cam)
            learned_error = rotation_error_deg(coarse.T_world_cam, target.T_world_cam)
            angle = viewing_angle_deg(fine, coarse.T_world_cam)
            answers.append(fine_error)
            if fine_error > NEAR_DEG and angle < AGREE_DEG:
                wrong_agreeing.append(f"{name} {episode.id} ({fine_error:.0f} deg)")
            print(
                f"{name} {episode.id} {episode.object_id} features {fine_error:.1f} deg "
                f"({features.inliers} inliers), learned {learned_error:.1f} deg, axes "
                f"{angle:.1f} deg apart",
                flush=True,
            )
    near = sum(error <= NEAR_DEG for error in answers)
    print(
        f"features answers: {len(answers)} of {looks} first looks, {near} within {NEAR_DEG:.0f}"
        f" deg; of the {len(answers) - near} others, {len(wrong_agreeing)} agreed with the "
        f"learned stage (axes within {AGREE_DEG:.0f} deg): {', '.join(wrong_agreeing)}"
    )


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2].split(","))
