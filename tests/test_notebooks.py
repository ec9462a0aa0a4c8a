"""The results notebook runs end to end against a small fixture results folder, writes its
tables there, and is committed with its outputs stripped."""

import shutil
from pathlib import Path

import nbformat
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "01-results.ipynb"
FIXTURE = ROOT / "tests" / "fixtures" / "results"


def test_results_notebook_is_stripped():
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    for cell in notebook.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None


def test_results_notebook_regenerates_the_tables(tmp_path, monkeypatch):
    results = tmp_path / "results"
    shutil.copytree(FIXTURE, results)
    monkeypatch.setenv("WBVS_RESULTS", str(results))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(notebook, timeout=300, kernel_name="python3").execute()
    tables = results / "tables"
    for metric in ("pcs", "add", "strict"):
        table_one = (tables / f"table1_{metric}.md").read_text()
        assert "003_cracker_box" in table_one and "| mean " in table_one
        assert "Ours+VS" in table_one and "±" in table_one  # the seeds' spread
    assert "Ours+VS (paper)" in (tables / "table1_add.md").read_text()
    for name in ("table2", "table2_fresh", "table2_vs", "table2_vs_fresh"):
        table_two = (tables / f"{name}.md").read_text()
        assert "reduction (%)" in table_two and "paper reduction (%)" in table_two
    assert "group h (main job)" in (tables / "ablation_arms.md").read_text()
    for sweep in (FIXTURE / "ablations").glob("*.csv"):
        assert (tables / f"ablation_{sweep.stem}.md").is_file()
    assert (tables / "pcs.png").stat().st_size > 1000
