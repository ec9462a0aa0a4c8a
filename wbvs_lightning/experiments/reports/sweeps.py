"""Sweep results for ``results/ablations``: a sweep's index copied without machine-local paths,
and its seed-mean table."""

import math
from pathlib import Path

import pandas as pd

SEED_KEY = "seed_everything"
METRICS = ("rot_err_median", "rot_err_mean", "rot_acc_15deg", "identity_err_median")
# the columns of index.csv that are not grid keys
INDEX_COLUMNS = ("point", "status", *METRICS, "best_rot_err_median", "step", "feature_std")
INDEX_COLUMNS += ("wall_s", "error", "run_dir", "command")


def copy_sweep_index(sweep_folder: Path, out: Path) -> Path:
    """Copy a sweep's ``index.csv`` to ``out/<sweep>.csv`` without its machine-local run paths."""
    source = sweep_folder / "index.csv"
    if not source.is_file():
        raise FileNotFoundError(f"{source} not found: run python -m wbvs_lightning sweep first")
    index = pd.read_csv(source).drop(columns=["run_dir"], errors="ignore")
    out.mkdir(parents=True, exist_ok=True)
    target = out / f"{sweep_folder.name}.csv"
    index.to_csv(target, index=False)
    return target


def sweep_table(index_csv: Path) -> pd.DataFrame:
    """One row per value of what the sweep varies, seeds pooled: seeds finished, mean and std
    over seeds of the final val median rotation error, its identity baseline and the final
    training feature spread."""
    index = pd.read_csv(index_csv)
    grid = [c for c in index.columns if c not in INDEX_COLUMNS and c != SEED_KEY]
    keys = [c for c in grid if index[c].nunique() > 1] or grid[:1]  # what the sweep varies
    if not keys:  # a sweep over seeds alone
        index = index.assign(run="all")
        keys = ["run"]
    points = index.groupby(keys, sort=False).size()
    finished = index[index["status"] == "finished"].groupby(keys, sort=False)
    table = pd.DataFrame(index=points.index)
    table["seeds"] = finished.size().reindex(points.index).fillna(0).astype(int)
    table["not finished"] = points - table["seeds"]
    if "step" in index:
        table["steps"] = finished["step"].max()
    for metric in ("rot_err_median", "identity_err_median", "feature_std"):
        if metric in index:
            table[f"{metric} mean"] = finished[metric].mean()
    if "rot_err_median" in index:
        table["rot_err_median std"] = finished["rot_err_median"].std()
    return table.round({c: 1 for c in table.columns if c.startswith(("rot_err", "identity"))})


def arm_summary(index_csv: Path, where: dict | None = None) -> dict:
    """One arm of a comparison across sweeps: the finished points of ``index_csv`` whose grid
    values match ``where`` (``{"lambda_geo": 1.0}``; all points if empty), seeds pooled: their
    number, steps, the mean and std of the final val median rotation error, the mean best
    median and the mean feature spread."""
    index = pd.read_csv(index_csv)
    chosen = index[index["status"] == "finished"]
    for key, value in (where or {}).items():
        if key not in index:
            raise KeyError(f"{index_csv} has no column {key!r}: its grid is {list(index.columns)}")
        chosen = chosen[chosen[key] == value]
    final = chosen["rot_err_median"]
    return {
        "seeds": len(chosen),
        "steps": int(chosen["step"].max()) if len(chosen) else 0,
        "rot_err_median mean": float(round(final.mean(), 1)),
        "rot_err_median std": float(round(final.std(), 1)),
        "best_rot_err_median mean": float(round(chosen["best_rot_err_median"].mean(), 1)),
        "feature_std mean": float(chosen["feature_std"].mean())
        if "feature_std" in chosen
        else math.nan,
    }
