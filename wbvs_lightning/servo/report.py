"""Writing a servo benchmark run: per-episode CSV, summary JSON, Table-I-style markdown,
PCS-vs-tolerance plot and trajectory strips."""

import csv
import json
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np

from .loop import EpisodeResult
from .metrics import pcs

CSV_FIELDS = [f.name for f in fields(EpisodeResult) if f.name != "views"]
TOLERANCES = np.linspace(0.0, 0.10, 101)


def read_results(path: Path) -> list[dict]:
    """Rows of an ``episodes.csv`` (numbers parsed), or ``[]`` if it does not exist yet."""
    if not path.is_file():
        return []
    with open(path) as handle:
        rows = list(csv.DictReader(handle))
    numeric = {
        "episode_id": int,
        "steps": int,
        "add": float,
        "rotation_error_deg": float,
        "translation_error_m": float,
        "baseline_deg": float,
    }
    return [{k: numeric.get(k, str)(v) for k, v in row.items()} for row in rows]


def append_result(path: Path, result: EpisodeResult) -> None:
    """Append one episode (writing the header first); each finished episode is on disk at once."""
    new = not path.is_file()
    with open(path, "a", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=CSV_FIELDS)
        if new:
            writer.writeheader()
        writer.writerow({k: v for k, v in asdict(result).items() if k != "views"})


def summarise(rows: list[dict], eps: float = 0.03) -> dict:
    """Per object and overall: PCS_eps, mean and median ADD, errors, steps, failures."""

    def block(selected: list[dict]) -> dict:
        add = np.array([r["add"] for r in selected])
        return {
            "episodes": len(selected),
            f"pcs_{eps}": float(pcs(add, eps)),
            "add_mean": float(add.mean()),
            "add_median": float(np.median(add)),
            "rotation_error_deg_median": float(
                np.median([r["rotation_error_deg"] for r in selected])
            ),
            "translation_error_m_median": float(
                np.median([r["translation_error_m"] for r in selected])
            ),
            "steps_mean": float(np.mean([r["steps"] for r in selected])),
            "ik_failed": sum(r["status"] == "ik_failed" for r in selected),
            "lost_object": sum(r["status"] == "lost_object" for r in selected),
        }

    objects = sorted({r["object_id"] for r in rows})
    return {
        "per_object": {o: block([r for r in rows if r["object_id"] == o]) for o in objects},
        "overall": block(rows),
        "eps": eps,
    }


def write_reports(out: Path, rows: list[dict], controller: str, eps: float = 0.03) -> dict:
    summary = summarise(rows, eps)
    summary["controller"] = controller
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    key = f"pcs_{eps}"
    columns = [
        ("episodes", "{}", "episodes"),
        (f"PCS_{eps}", "{:.2f}", key),
        ("ADD mean (m)", "{:.4f}", "add_mean"),
        ("ADD median (m)", "{:.4f}", "add_median"),
        ("rot. err. median (deg)", "{:.1f}", "rotation_error_deg_median"),
        ("steps", "{:.1f}", "steps_mean"),
        ("IK failed", "{}", "ik_failed"),
    ]
    lines = [
        "| object | " + " | ".join(c[0] for c in columns) + " |",
        "|---" * (len(columns) + 1) + "|",
    ]
    for name, block in [*summary["per_object"].items(), ("overall", summary["overall"])]:
        lines.append(
            f"| {name} | " + " | ".join(fmt.format(block[k]) for _, fmt, k in columns) + " |"
        )
    (out / "table.md").write_text(f"Controller: {controller}\n\n" + "\n".join(lines) + "\n")
    plot_pcs(out / "pcs.png", {controller: np.array([r["add"] for r in rows])})
    return summary


def plot_pcs(path: Path, adds: dict[str, np.ndarray]) -> None:
    """PCS over ADD tolerances 0-10 cm, one curve per controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(4.5, 3.2))
    for name, add in adds.items():
        axis.plot(TOLERANCES * 100, pcs(add, TOLERANCES), label=name)
    axis.set_xlabel("ADD tolerance (cm)")
    axis.set_ylabel("PCS")
    axis.set_ylim(0, 1.02)
    axis.grid(alpha=0.3)
    axis.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def save_strip(path: Path, result: EpisodeResult, frames: int = 4) -> None:
    """Target, start, an intermediate and the final wrist image side by side."""
    import cv2

    views = result.views
    chosen = (
        [views[0], views[1]]
        + ([views[len(views) // 2 + 1]] if len(views) > 3 else [])
        + [views[-1]]
    )
    strip = np.concatenate([v.rgb for v in chosen[:frames]], axis=1)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(strip, cv2.COLOR_RGB2BGR))


def compare_runs(run_dirs: list[Path], out: Path, eps: float = 0.03) -> str:
    """Table I: PCS_eps and mean ADD per object (rows) and controller run (columns), plus a
    PCS-vs-tolerance plot of all runs; written to ``out/summary.md`` and ``out/pcs.png``."""
    runs = {d.name: read_results(d / "episodes.csv") for d in run_dirs}
    runs = {name: rows for name, rows in runs.items() if rows}
    if not runs:
        raise FileNotFoundError(f"no episodes.csv under {[str(d) for d in run_dirs]}")
    summaries = {name: summarise(rows, eps) for name, rows in runs.items()}
    objects = sorted({o for s in summaries.values() for o in s["per_object"]})
    header = "| object | " + " | ".join(f"{n} PCS_{eps} | {n} ADD (m)" for n in runs) + " |"
    lines = [header, "|---" * (1 + 2 * len(runs)) + "|"]
    for name in [*objects, "overall"]:
        cells = []
        for summary in summaries.values():
            block = summary["overall"] if name == "overall" else summary["per_object"].get(name)
            cells += (
                ["-", "-"]
                if block is None
                else [f"{block[f'pcs_{eps}']:.2f}", f"{block['add_mean']:.4f}"]
            )
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    table = "\n".join(lines) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.md").write_text(table)
    plot_pcs(
        out / "pcs.png", {name: np.array([r["add"] for r in rows]) for name, rows in runs.items()}
    )
    return table
