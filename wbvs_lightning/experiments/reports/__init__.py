"""Reports grouped by what they report, read from run folders and ``results/`` alone:

* ``training``: finished fits (``report-training`` -> ``results/training``);
* ``servo``: a servo run's files (``episodes.csv``, ``summary.json``, ``table.md``, ``pcs.png``,
  strips), the comparison of runs (``report-servo``) and the notebook's PCS curves;
* ``paper``: Tables I and II as the paper lays them out, with its figures beside ours;
* ``sweeps``: sweep indexes for ``results/ablations`` (``report-sweep``) and their tables;
* ``tables``: the one markdown table writer.

``notebooks/01-results.ipynb`` uses this package through the names below.
"""

import os
from pathlib import Path

from .paper import centering_table, method_table
from .servo import TOLERANCES, pcs_curves
from .sweeps import arm_summary, copy_sweep_index, sweep_table
from .tables import markdown_table
from .training import training_summary, write_summary

RESULTS_ENV = "WBVS_RESULTS"


def results_dir() -> Path:
    """``$WBVS_RESULTS`` if set, else ``results/`` of this repository."""
    folder = Path(os.environ.get(RESULTS_ENV) or Path(__file__).resolve().parents[3] / "results")
    if not folder.is_dir():
        raise FileNotFoundError(
            f"{RESULTS_ENV}={folder} is not a folder: point it at a results/ folder, or unset it"
        )
    return folder


__all__ = [
    "TOLERANCES",
    "arm_summary",
    "centering_table",
    "copy_sweep_index",
    "markdown_table",
    "method_table",
    "pcs_curves",
    "results_dir",
    "sweep_table",
    "training_summary",
    "write_summary",
]
