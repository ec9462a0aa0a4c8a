"""Tables I and II in the paper's layout, from servo runs' episodes."""

import csv
import shutil
from pathlib import Path

import pytest

from wbvs_lightning.experiments.reports import centering_table, method_table, pcs_curves

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "results" / "servo" / "ibvs_ycb6"


def make_run(results: Path, name: str, add_m: float) -> None:
    """A copy of the fixture's six episodes (three of each of two objects) with every ADD set
    to ``add_m`` and the rest of each row kept."""
    folder = results / "servo" / name
    folder.mkdir(parents=True)
    with open(FIXTURE / "episodes.csv") as handle:
        rows = list(csv.DictReader(handle))
    for row in rows:
        row["add"] = str(add_m)
    with open(folder / "episodes.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def test_a_method_of_several_seeds_shows_mean_and_std_beside_the_papers_figure(tmp_path):
    make_run(tmp_path, "a0", 0.01)
    make_run(tmp_path, "a1", 0.05)
    make_run(tmp_path, "b", 0.02)
    runs = {"Ours+VS": ["a0", "a1"], "IBVS": "b"}
    add = method_table(tmp_path, runs, "add_mean", paper={"Ours+VS": "Ours+VS"})
    assert list(add.columns) == ["Ours+VS", "Ours+VS (paper)", "IBVS"]
    assert add.loc["003_cracker_box", "Ours+VS"] == "3.00 ± 2.83"  # 1 and 5 cm
    assert add.loc["mean", "IBVS"] == "2.00"
    assert add.loc["003_cracker_box", "Ours+VS (paper)"] == "1.81"
    # the paper's mean over the objects of the table (the fixture's cracker and gelatin boxes)
    assert add.loc["mean", "Ours+VS (paper)"] == "1.29"
    pcs = method_table(tmp_path, runs, "pcs_0.03", paper={"Ours+VS": "Ours+VS"})
    assert pcs.loc["mean", "Ours+VS"] == "0.50 ± 0.71" and pcs.loc["mean", "IBVS"] == "1.00"
    strict = method_table(tmp_path, runs, "strict_success", paper={"Ours+VS": "Ours+VS"})
    assert "Ours+VS (paper)" not in strict.columns  # the paper reports no strict success


def test_the_centering_table_pairs_seeds_and_gives_the_papers_reduction(tmp_path):
    for seed, (centred, uncentred) in enumerate([(0.01, 0.04), (0.02, 0.04)]):
        make_run(tmp_path, f"c{seed}", centred)
        make_run(tmp_path, f"u{seed}", uncentred)
    table = centering_table(tmp_path, ["c0", "c1"], ["u0", "u1"])
    row = table.loc["009_gelatin_box"]
    assert row["ADD w/o centering (cm)"] == "4.00 ± 0.00"
    assert row["ADD with centering (cm)"] == "1.50 ± 0.71"
    assert row["reduction (%)"] == "62.5 ± 17.7"  # 75 % and 50 %
    assert row["paper reduction (%)"] == "77.7"
    assert table.loc["mean", "paper w/o (cm)"] != "-"
    with pytest.raises(ValueError, match="one of each per seed"):
        centering_table(tmp_path, ["c0", "c1"], ["u0"])


def test_pcs_curves_pool_a_labels_runs(tmp_path):
    make_run(tmp_path, "a0", 0.01)
    make_run(tmp_path, "a1", 0.05)
    curves = pcs_curves(tmp_path, {"two": ["a0", "a1"], "one": "a0"})
    assert curves["two"][30] == pytest.approx(0.5) and curves["one"][30] == pytest.approx(1.0)
    shutil.rmtree(tmp_path / "servo" / "a1")
    with pytest.raises(FileNotFoundError, match="run python -m wbvs_lightning servo"):
        pcs_curves(tmp_path, {"two": ["a0", "a1"]})
