"""How far apart two worlds' one-shot estimates are (issue 40; a diagnostic): for each pair of
``bench-estimate`` CSVs of one model (SAPIEN, then Mitsuba, the same episodes), the median
errors, their ratio with a 90 % bootstrap interval over the episodes, and the geometric mean of
each episode's own ratio (the gap pair by pair, whatever the median does).

    W=results/servo/worlds
    .venv/bin/python results/servo/experiments/world_ratio.py \
        $W/estimate_seed0d_sapien.csv $W/estimate_seed0d_mitsuba.csv
"""

import argparse

import numpy as np
import pandas as pd

KEY = ["file", "episode"]


def paired_errors(sapien_csv: str, mitsuba_csv: str) -> pd.DataFrame:
    """The one-estimate rows (``rolls`` 1) of both files, matched episode by episode."""
    frames = [
        pd.read_csv(path).query("rolls == 1")[[*KEY, "rotation_deg"]]
        for path in (sapien_csv, mitsuba_csv)
    ]
    paired = frames[0].merge(frames[1], on=KEY, suffixes=("_sapien", "_mitsuba"), validate="1:1")
    if len(paired) != len(frames[0]) or len(paired) != len(frames[1]):
        raise SystemExit(f"{sapien_csv} and {mitsuba_csv} do not hold the same episodes")
    return paired.dropna()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument(
        "csvs", nargs="+", help="SAPIEN CSV, Mitsuba CSV, [SAPIEN CSV, Mitsuba CSV, ...]"
    )
    parser.add_argument("--draws", type=int, default=5000)
    args = parser.parse_args()
    if len(args.csvs) % 2:
        parser.error("give the CSVs in pairs: SAPIEN, then Mitsuba")
    rng = np.random.default_rng(0)
    print(
        "| SAPIEN CSV | pairs | median SAPIEN / Mitsuba | ratio (90 % interval) "
        "| the pairs' ratios, geometric mean |"
    )
    print("|---|---|---|---|---|")
    for sapien_csv, mitsuba_csv in zip(args.csvs[::2], args.csvs[1::2], strict=True):
        paired = paired_errors(sapien_csv, mitsuba_csv)
        sapien, mitsuba = (
            paired["rotation_deg_sapien"].to_numpy(),
            paired["rotation_deg_mitsuba"].to_numpy(),
        )
        draws = rng.integers(0, len(paired), (args.draws, len(paired)))
        ratios = np.median(mitsuba[draws], axis=1) / np.median(sapien[draws], axis=1)
        low, high = np.percentile(ratios, [5, 95])
        each = np.exp(np.mean(np.log(np.maximum(mitsuba, 1e-3) / np.maximum(sapien, 1e-3))))
        medians = np.median(sapien), np.median(mitsuba)
        print(
            f"| `{sapien_csv.split('/')[-1]}` | {len(paired)} "
            f"| {medians[0]:.1f} / {medians[1]:.1f} | {medians[1] / medians[0]:.2f}x "
            f"({low:.2f}-{high:.2f}) | {each:.2f}x |"
        )


if __name__ == "__main__":
    main()
