"""Tables I and II laid out as the paper lays them out (one row per object and the mean, one
column per method, one table per metric), with the paper's figures beside ours.

A method given several servo runs (one per training seed) shows ``mean ± std`` over them. The
paper's figures are from its Tables I and II (Huh et al. 2022), for the six of its seven objects
that ship here (its chip can does not); its ``mean`` row is over the objects of our table.
"""

from pathlib import Path

import numpy as np
import pandas as pd

from .servo import run_names, servo_episodes, summarise

# Table I of the paper: (PCS_0.03, ADD in metres) per method and object; "-" there is absent here
PAPER_TABLE_ONE = {
    "IBVS": {
        "003_cracker_box": (0.00, 0.1246),
        "009_gelatin_box": (0.07, 0.0568),
        "002_master_chef_can": (0.02, 0.0832),
        "006_mustard_bottle": (0.02, 0.0749),
        "035_power_drill": (0.00, 0.1389),
        "005_tomato_soup_can": (0.02, 0.0572),
    },
    "PoseCNN+VS": {
        "003_cracker_box": (0.64, 0.0351),
        "009_gelatin_box": (0.94, 0.0236),
        "002_master_chef_can": (0.39, 0.0417),
        "006_mustard_bottle": (0.13, 0.0457),
        "035_power_drill": (0.35, 0.0396),
        "005_tomato_soup_can": (0.76, 0.0313),
    },
    "RPR+VS": {
        "003_cracker_box": (0.46, 0.0392),
        "009_gelatin_box": (0.89, 0.0172),
        "002_master_chef_can": (0.76, 0.0282),
        "006_mustard_bottle": (0.79, 0.0227),
        "035_power_drill": (0.44, 0.0423),
        "005_tomato_soup_can": (0.92, 0.0159),
    },
    "Ours+VS": {
        "003_cracker_box": (0.91, 0.0181),
        "009_gelatin_box": (0.99, 0.0077),
        "002_master_chef_can": (1.00, 0.0103),
        "006_mustard_bottle": (1.00, 0.0074),
        "035_power_drill": (0.91, 0.0160),
        "005_tomato_soup_can": (1.00, 0.0070),
    },
}
# Table II of the paper: ADD (metres) without and with object centering
PAPER_TABLE_TWO = {
    "003_cracker_box": (0.1920, 0.0703),
    "009_gelatin_box": (0.3220, 0.0717),
    "002_master_chef_can": (0.2721, 0.0950),
    "006_mustard_bottle": (0.2020, 0.0734),
    "035_power_drill": (0.2069, 0.1027),
    "005_tomato_soup_can": (0.2799, 0.1184),
}
METRICS = {  # summarise's key: (title, scale, format)
    "pcs_0.03": ("PCS_0.03", 1.0, "{:.2f}"),
    "add_mean": ("ADD (cm)", 100.0, "{:.2f}"),
    "strict_success": ("strict success", 1.0, "{:.2f}"),  # this project's; the paper has none
}
MEAN = "mean"


def per_object(results: Path, runs: str | list[str], key: str, scale: float = 1.0) -> pd.DataFrame:
    """``key`` of ``summarise`` per object (rows, and their mean) and run (columns), times
    ``scale``. The mean row is the mean over objects, as the paper's."""
    columns = {}
    for run in run_names(runs):
        summary = summarise(servo_episodes(results, run))["per_object"]
        columns[run] = {obj: block[key] * scale for obj, block in summary.items()}
    frame = pd.DataFrame(columns)
    frame.loc[MEAN] = frame.mean()
    frame.index.name = "object"
    return frame


def mean_std(frame: pd.DataFrame, template: str) -> pd.Series:
    """Each row's mean over the columns, with `` ± std`` where there are several."""
    mean, std = frame.mean(axis=1), frame.std(axis=1)
    if frame.shape[1] == 1:
        return mean.map(template.format)
    return pd.Series(
        {
            i: f"{template.format(m)} ± {template.format(s)}"
            for i, m, s in zip(frame.index, mean, std, strict=True)
        }
    )


def paper_values(values: dict[str, float], objects: pd.Index) -> pd.Series:
    """The paper's figure per object of ``objects`` (NaN where it has none) and their mean."""
    cells = pd.Series({obj: values.get(obj, np.nan) for obj in objects if obj != MEAN})
    cells[MEAN] = cells.mean(skipna=False)
    return cells


def formatted(series: pd.Series, template: str) -> pd.Series:
    return series.map(lambda value: "-" if np.isnan(value) else template.format(value))


def method_table(
    results: Path,
    runs: dict[str, str | list[str]],
    metric: str,
    paper: dict[str, str] | None = None,
) -> pd.DataFrame:
    """Table I for one metric of ``METRICS``: one column per labelled method
    (``{"Ours+VS": ["run_seed0", "run_seed1"], ...}``, ``mean ± std`` over its runs), and for
    each ``paper`` entry (our label -> the paper's method) the paper's figure beside it."""
    title, scale, template = METRICS[metric]
    paper = paper or {}
    table = {}
    for label, label_runs in runs.items():
        frame = per_object(results, label_runs, metric, scale)
        table[label] = mean_std(frame, template)
        if label in paper and metric in ("pcs_0.03", "add_mean"):
            method = paper[label]
            column = 0 if metric == "pcs_0.03" else 1
            values = {o: v[column] * scale for o, v in PAPER_TABLE_ONE[method].items()}
            table[f"{method} (paper)"] = formatted(paper_values(values, frame.index), template)
    out = pd.DataFrame(table)
    out.index.name = f"object ({title})"
    return out


def centering_table(results: Path, centred: list[str], uncentred: list[str]) -> pd.DataFrame:
    """Table II: mean ADD (cm) per object without and with object centering (``mean ± std``
    over the seeds' servo runs), the reduction (the share of the uncentred ADD that centering
    removes, %, per seed pair ``centred[i]`` / ``uncentred[i]``; in the mean row, of the mean
    ADDs) and the paper's figures."""
    if len(centred) != len(uncentred):
        raise ValueError(
            f"{len(centred)} centred and {len(uncentred)} uncentred runs: give one of each per seed"
        )
    without = per_object(results, uncentred, "add_mean", 100.0)
    with_ = per_object(results, centred, "add_mean", 100.0)
    reduction = pd.DataFrame(
        (without.to_numpy() - with_.to_numpy()) / without.to_numpy() * 100, index=without.index
    )
    paper_without = paper_values({o: v[0] * 100 for o, v in PAPER_TABLE_TWO.items()}, without.index)
    paper_with = paper_values({o: v[1] * 100 for o, v in PAPER_TABLE_TWO.items()}, without.index)
    table = pd.DataFrame(
        {
            "ADD w/o centering (cm)": mean_std(without, "{:.2f}"),
            "ADD with centering (cm)": mean_std(with_, "{:.2f}"),
            "reduction (%)": mean_std(reduction, "{:.1f}"),
            "paper w/o (cm)": formatted(paper_without, "{:.2f}"),
            "paper with (cm)": formatted(paper_with, "{:.2f}"),
            "paper reduction (%)": formatted((1 - paper_with / paper_without) * 100, "{:.1f}"),
        }
    )
    table.index.name = "object"
    return table
