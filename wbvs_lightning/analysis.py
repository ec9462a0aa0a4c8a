"""Tables and figures from ``results/`` alone (the notebook's back end): the servo Table I and
Table II equivalents, the ablation sweeps averaged over seeds and PCS-vs-tolerance curves.

Layout read: ``results/servo/<run>/episodes.csv`` (``python -m wbvs_lightning servo``) and
``results/ablations/<sweep>.csv`` (``python -m wbvs_lightning report-sweep``).
"""

import os
from pathlib import Path

import numpy as np
import pandas as pd

from .servo.metrics import pcs
from .servo.report import TOLERANCES, read_results, summarise
from .sweep import INDEX_COLUMNS, SEED_KEY
from .tables import markdown_table

__all__ = ["markdown_table"]  # the notebook's writer too

RESULTS_ENV = "WBVS_RESULTS"


def results_dir() -> Path:
    """``$WBVS_RESULTS`` if set, else ``results/`` of this repository."""
    return Path(os.environ.get(RESULTS_ENV) or Path(__file__).resolve().parents[1] / "results")


def servo_episodes(results: Path, run: str) -> list[dict]:
    """The episode rows of ``results/servo/<run>/episodes.csv``."""
    path = results / "servo" / run / "episodes.csv"
    rows = read_results(path)
    if not rows:
        raise FileNotFoundError(
            f"{path} not found or empty: run python -m wbvs_lightning servo --out {path.parent}"
        )
    return rows


def servo_table(results: Path, runs: dict[str, str]) -> pd.DataFrame:
    """Table I: per object (and overall) PCS_0.01, PCS_0.03, strict success and mean ADD (cm)
    of each labelled servo run (``{"IBVS": "ibvs_ycb6", ...}``), from
    ``servo.report.summarise``."""
    columns = {}
    for label, run in runs.items():
        summary = summarise(servo_episodes(results, run))
        blocks = {**summary["per_object"], "overall": summary["overall"]}
        for name, key, scale in (
            ("PCS_0.01", "pcs_0.01", 1),
            ("PCS_0.03", "pcs_0.03", 1),
            ("strict", "strict_success", 1),
            ("ADD (cm)", "add_mean", 100),
        ):
            columns[f"{label} {name}"] = {o: round(b[key] * scale, 2) for o, b in blocks.items()}
    table = pd.DataFrame(columns)
    table.index.name = "object"
    return table


def centering_table(results: Path, centred: str, uncentred: str) -> pd.DataFrame:
    """Table II: mean ADD (cm) per object without and with object centering, and the
    reduction (share of the uncentred ADD removed by centering, %)."""
    table = pd.DataFrame(
        {
            "ADD w/o centering (cm)": servo_table(results, {"w/o": uncentred})["w/o ADD (cm)"],
            "ADD with centering (cm)": servo_table(results, {"with": centred})["with ADD (cm)"],
        }
    )
    without, with_ = table.iloc[:, 0], table.iloc[:, 1]
    table["reduction (%)"] = ((without - with_) / without * 100).round(1)
    return table


def pcs_curves(results: Path, runs: dict[str, str]) -> dict[str, np.ndarray]:
    """PCS at each ADD tolerance of ``servo.report.TOLERANCES`` (0-10 cm), per labelled run."""
    return {
        label: pcs(np.array([row["add"] for row in servo_episodes(results, run)]), TOLERANCES)
        for label, run in runs.items()
    }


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
