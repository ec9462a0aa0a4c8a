"""The end check's appearance agreement at the target's own pose, in either world (issue 40).

    # each episode's object seen from its target pose: the target image against current looks
    # 0 and 1 (the staged light, occluder and noise), and look 0 against look 1 (noise alone)
    .venv/bin/python results/servo/experiments/end_agreement.py at-target --world mitsuba \
        --episodes ycb6_perturbed.json --ids 0 5 6 23 24 29 30 41
    # the same episodes run by ours+vs (predicted masks): the last look against the target
    .venv/bin/python results/servo/experiments/end_agreement.py ends --world sapien \
        --episodes ycb6_perturbed.json --ids 0 2 6 23 --ckpt CKPT --segmenter SEG

Each prints the loop's ``metrics.appearance_agreement`` (``print``) and a candidate measured
and not kept, the same band-pass of ``log(g + mean g)`` of the grey levels (``log``: shading
and a tone curve become offsets there), with the simulator's masks at the target pose.
"""

import argparse

import cv2
import numpy as np

from wbvs_lightning.experiments.servo_run import known_objects
from wbvs_lightning.servo import metrics
from wbvs_lightning.servo.episodes import load_episodes, resolve_episodes_path
from wbvs_lightning.sim.worlds import world_per_object


def log_agreement(rgb_a, mask_a, rgb_b, mask_b) -> float:
    """``metrics.appearance_agreement`` of ``log(g + mean g)`` in place of the grey levels."""
    rgb_b, mask_b = metrics.resized_like(rgb_b, mask_b, rgb_a)
    shared = mask_a & mask_b
    rows, cols = np.nonzero(shared)
    box = np.s_[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1]
    height, width = shared[box].shape
    scale = metrics.AGREEMENT_SIDE_PX / max(height, width)
    size = (max(round(width * scale), 1), max(round(height * scale), 1))
    inner = cv2.resize(shared[box].astype(np.uint8), size, interpolation=cv2.INTER_NEAREST)
    inner = cv2.erode(inner, np.ones((2 * metrics.EDGE_PX + 1,) * 2, np.uint8)) > 0
    band = []
    for rgb in (rgb_a, rgb_b):
        grey = rgb.astype(np.float64) @ metrics.GREY_WEIGHTS
        small = cv2.resize(
            np.log(grey[box] + grey[shared].mean()), size, interpolation=cv2.INTER_AREA
        )
        fine, coarse = (cv2.GaussianBlur(small, (0, 0), s) for s in metrics.PRINT_BAND_PX)
        detail = (fine - coarse)[inner]
        band.append(detail - detail.mean())
    a, b = band
    return float((a * b).mean() / np.sqrt((a * a).mean() * (b * b).mean()))


def both(a, b) -> str:
    return (
        f"print {metrics.appearance_agreement(a.rgb, a.mask, b.rgb, b.mask):.3f} "
        f"log {log_agreement(a.rgb, a.mask, b.rgb, b.mask):.3f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("mode", choices=("at-target", "ends"))
    parser.add_argument("--world", default="sapien")
    parser.add_argument("--episodes", default="ycb6_perturbed.json")
    parser.add_argument("--ids", type=int, nargs="+", required=True)
    parser.add_argument("--ckpt")
    parser.add_argument("--segmenter")
    args = parser.parse_args()
    episodes, config = load_episodes(resolve_episodes_path(args.episodes), known_objects(None))
    worlds = world_per_object(args.world, config)
    chosen = [e for e in episodes if e.id in args.ids]
    if args.mode == "at-target":
        for episode in chosen:
            world = worlds(episode.object_id)
            world.stage(episode.perturbation)
            q = np.asarray(episode.q_target)
            target, look0, look1 = world.render(q), world.render(q, 0), world.render(q, 1)
            kinds = "+".join(episode.perturbation.kinds) if episode.perturbation else "none"
            print(
                f"{args.world} {episode.id} {episode.object_id} {kinds}: target-look0 "
                f"{both(look0, target)}, target-look1 {both(look1, target)}, "
                f"look0-look1 {both(look0, look1)}"
            )
        return
    from wbvs_lightning.servo.controllers import make_controller
    from wbvs_lightning.servo.loop import PredictedMasks, run_episode
    from wbvs_lightning.sim.assets import load_objects
    from wbvs_lightning.sim.kinematics import PandaKinematics

    controller = make_controller("ours+vs", args.ckpt, config.K.numpy())
    masks = PredictedMasks.of("predicted", args.segmenter)
    kinematics = PandaKinematics()
    for episode in chosen:
        asset = load_objects([episode.object_id])[0]
        world = worlds(episode.object_id)
        result = run_episode(episode, asset, world, kinematics, controller, masks=masks)
        print(
            f"{args.world} {episode.id} {episode.object_id} {result.status} "
            f"{result.rotation_error_deg:.1f} deg: last look-target "
            f"{both(result.views[-1], result.views[0])}"
        )


if __name__ == "__main__":
    main()
