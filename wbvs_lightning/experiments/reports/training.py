"""Summaries of finished runs for ``results/``: read Lightning's CSV logs, write CSV + markdown."""

import csv
from pathlib import Path

import pandas as pd

from .tables import markdown_table

METRICS = [
    "rot_err_median",
    "rot_err_mean",
    "rot_acc_15deg",
    "rot_err_median_0_60",
    "rot_err_median_60_120",
    "rot_err_median_120_180",
    "identity_err_median",
]


def latest_version(run_root: Path) -> Path:
    versions = sorted(run_root.glob("version_*"), key=lambda p: int(p.name.split("_")[1]))
    if not versions:
        raise FileNotFoundError(
            f"no version_* folder under {run_root}: pass the logger name of a fit run "
            "(trainer.logger.init_args.name) and the folder its runs are in (--runs_dir)"
        )
    return versions[-1]


def validation_rows(run: Path) -> list[dict[str, float]]:
    """The logged validation rows of a run, in order, as floats keyed without ``val/``."""
    rows = []
    with open(run / "metrics.csv") as handle:
        for row in csv.DictReader(handle):
            if row.get("val/rot_err_median"):
                rows.append(
                    {
                        k.removeprefix("val/"): float(v)
                        for k, v in row.items()
                        if v and (k.startswith("val/") or k == "step")
                    }
                )
    return rows


def wall_minutes(run: Path) -> float:
    """Minutes from the run's start (its saved ``config.yaml``) to its last logged metrics."""
    return ((run / "metrics.csv").stat().st_mtime - (run / "config.yaml").stat().st_mtime) / 60


def training_summary(runs_dir: Path, names: list[str]) -> list[dict]:
    """Per name: validation at initialisation (``runs/init_<name>``, a ``validate`` run of the
    untrained model, if there is one; else NaN), at the end (overall and per object) and at the
    best checkpoint of ``runs/<name>`` (latest version of each), and the fit's wall time."""
    summary = []
    for name in names:
        init = runs_dir / f"init_{name}"
        start = validation_rows(latest_version(init))[-1] if init.is_dir() else {}
        run = latest_version(runs_dir / name)
        fit_rows = validation_rows(run)
        end = fit_rows[-1]
        best = min(fit_rows, key=lambda r: r["rot_err_median"])
        row = {
            "run": name,
            "steps": int(end["step"]) + 1,
            "start_rot_err_median": start.get("rot_err_median", float("nan")),
            "best_step": int(best["step"]) + 1,
            "best_rot_err_median": best["rot_err_median"],
        }
        row.update({f"end_{key}": end.get(key, float("nan")) for key in METRICS})
        row["wall_min"] = wall_minutes(run)
        row.update({f"end_{k}": v for k, v in end.items() if k.startswith("rot_err_median/")})
        summary.append(row)
    return summary


COLUMNS = [  # (title, key, format) of the markdown table
    ("run", "run", "{}"),
    ("steps", "steps", "{}"),
    ("start median", "start_rot_err_median", "{:.1f}"),
    ("end median", "end_rot_err_median", "{:.1f}"),
    ("end mean", "end_rot_err_mean", "{:.1f}"),
    ("share < 15 deg", "end_rot_acc_15deg", "{:.2f}"),
    ("0-60", "end_rot_err_median_0_60", "{:.1f}"),
    ("60-120", "end_rot_err_median_60_120", "{:.1f}"),
    ("120-180", "end_rot_err_median_120_180", "{:.1f}"),
    ("identity median", "end_identity_err_median", "{:.1f}"),
    ("wall min", "wall_min", "{:.1f}"),
]


def write_summary(rows: list[dict], out: Path) -> None:
    """``summary.csv`` (all fields) and ``summary.md`` (rotation errors in degrees)."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "summary.csv", "w", newline="") as handle:
        fields = list(dict.fromkeys(key for row in rows for key in row))
        writer = csv.DictWriter(handle, fieldnames=fields, restval="")
        writer.writeheader()
        writer.writerows(rows)
    frame = pd.DataFrame([{title: row[key] for title, key, _ in COLUMNS} for row in rows])
    formats = {title: fmt for title, _, fmt in COLUMNS}
    (out / "summary.md").write_text(markdown_table(frame, formats, index=False))
