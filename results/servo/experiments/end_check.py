"""How well the servo's end check tells a true end from a twin view (issue 40), read off SAPIEN.

    # a servo run that also keeps the images of every end check (ends.npz beside its files)
    .venv/bin/python results/servo/experiments/end_check.py run --ckpt CKPT \
        --episodes FILE --out DIR [--masks predicted --segmenter SEG]
    # each candidate agreement over the ends of such runs: true ends (<= 5 deg, 2 cm) against false
    .venv/bin/python results/servo/experiments/end_check.py report DIR [DIR ...]

The candidates: the grey-level NCC the loop used before (``grey``), the loop's own
``metrics.appearance_agreement`` now (``print``: grey levels band-passed at the object's size),
and the gradient directions' agreement (``gradients``). For each: the lowest of the true ends,
their 2 % quantile and the highest of the false ends; a check separates where the first is above
the last.
"""

import argparse
import csv
from pathlib import Path

import numpy as np

from wbvs_lightning.servo.metrics import GREY_WEIGHTS, appearance_agreement, resized_like


def run(args: argparse.Namespace) -> None:
    from wbvs_lightning.experiments.servo_run import run_benchmark
    from wbvs_lightning.servo import api

    ends: list[dict] = []
    end_check = api.Servo._end_check

    def keeping_images(servo: api.Servo) -> tuple[float, float]:
        agreement, turn = end_check(servo)
        current, target = servo.current, servo.target
        ends.append(
            {"cur_rgb": current.rgb, "cur_mask": current.mask, "tar_rgb": target.rgb}
            | {"tar_mask": target.mask, "turn": turn}
        )
        return agreement, turn

    api.Servo._end_check = keeping_images
    run_benchmark(
        "ours+vs", args.episodes, args.out, checkpoint=args.ckpt, masks=args.masks,
        segmenter=args.segmenter, progress=False,
    )  # fmt: skip
    arrays = {
        f"{key}_{i}": np.asarray(value) for i, e in enumerate(ends) for key, value in e.items()
    }
    np.savez_compressed(Path(args.out) / "ends.npz", **arrays)
    print(f"{len(ends)} end checks kept in {args.out}/ends.npz")


def grey_ncc(rgb_a, mask_a, rgb_b, mask_b) -> float:
    shared = mask_a & mask_b
    a, b = (rgb.astype(np.float64)[shared] @ GREY_WEIGHTS for rgb in (rgb_a, rgb_b))
    return float(np.corrcoef(a, b)[0, 1])


def gradient_agreement(rgb_a, mask_a, rgb_b, mask_b) -> float:
    import cv2

    shared = mask_a & mask_b
    ga, gb = (
        [cv2.Sobel(rgb.astype(np.float64) @ GREY_WEIGHTS, cv2.CV_64F, *d) for d in ((1, 0), (0, 1))]
        for rgb in (rgb_a, rgb_b)
    )
    dot = (ga[0] * gb[0] + ga[1] * gb[1])[shared]
    return float(dot.sum() / (np.hypot(*ga) * np.hypot(*gb))[shared].sum())


def report(folders: list[Path]) -> None:
    checks = {"grey": grey_ncc, "print": appearance_agreement, "gradients": gradient_agreement}
    scores: dict[str, dict[bool, list[float]]] = {name: {True: [], False: []} for name in checks}
    for folder in folders:
        ends = np.load(folder / "ends.npz")
        with open(folder / "episodes.csv") as handle:
            rows = [r for r in csv.DictReader(handle) if r["status"] in ("converged", "uncertain")]
        for i, row in enumerate(rows):  # one end check per such episode, in the run's order
            rgb, mask = resized_like(
                ends[f"tar_rgb_{i}"], ends[f"tar_mask_{i}"], ends[f"cur_rgb_{i}"]
            )
            images = (
                ends[f"cur_rgb_{i}"],
                ends[f"cur_mask_{i}"].astype(bool),
                rgb,
                mask.astype(bool),
            )
            true_end = (
                float(row["rotation_error_deg"]) <= 5 and float(row["translation_error_m"]) <= 0.02
            )
            values = {name: check(*images) for name, check in checks.items()}
            for name, value in values.items():
                scores[name][true_end].append(value)
            if not true_end:
                print(
                    f"false end: {folder.name} episode {row['episode_id']} {row['object_id']}"
                    f" {float(row['rotation_error_deg']):.1f} deg, learned turn"
                    f" {float(ends[f'turn_{i}']):.1f}: "
                    + ", ".join(f"{name} {value:.3f}" for name, value in values.items())
                )
    print("| check | true ends | lowest true | 2 % of true | highest false | separates |")
    print("|---|---|---|---|---|---|")
    for name, by_truth in scores.items():
        true, false = np.array(by_truth[True]), np.array(by_truth[False])
        highest = false.max() if len(false) else np.nan
        print(
            f"| {name} | {len(true)} | {true.min():.3f} | {np.quantile(true, 0.02):.3f} | "
            f"{highest:.3f} | {'yes' if true.min() > highest else 'no'} |"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    runner = commands.add_parser("run")
    runner.add_argument("--ckpt", required=True)
    runner.add_argument("--episodes", required=True)
    runner.add_argument("--out", required=True, type=Path)
    runner.add_argument("--masks", default="simulator")
    runner.add_argument("--segmenter")
    reporter = commands.add_parser("report")
    reporter.add_argument("folders", nargs="+", type=Path)
    args = parser.parse_args()
    run(args) if args.command == "run" else report(args.folders)


if __name__ == "__main__":
    main()
