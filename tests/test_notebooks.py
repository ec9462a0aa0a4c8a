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
    table_one = (tables / "table1.md").read_text()
    assert "IBVS PCS_0.03" in table_one and "003_cracker_box" in table_one
    assert "overall" in table_one
    assert "reduction (%)" in (tables / "table2.md").read_text()
    for sweep in (FIXTURE / "ablations").glob("*.csv"):
        assert (tables / f"ablation_{sweep.stem}.md").is_file()
    assert (tables / "pcs.png").stat().st_size > 1000
