"""Notebooks run top to bottom in quick mode, and are committed without outputs.

The planning notebooks run from ``tests/test_notebooks_planning.py``: pytest-xdist's
``--dist loadfile`` keeps a file in one worker, and the notebooks are the suite's longest
tests, so two files let both workers run them."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))
PLANNING = ("03_uav_planning.ipynb", "05_real_terrain.ipynb")   # test_notebooks_planning.py


def test_there_are_notebooks():
    assert NOTEBOOKS, "no notebooks found"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_committed_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert not cell.outputs and cell.execution_count is None, (
                f"{path.name} has outputs: strip them before committing")


def run_quick(path, tmp_path, monkeypatch):
    """Execute the notebook at ``path`` in quick mode; assert that no cell raised."""
    monkeypatch.setenv("JIWOA_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if o.output_type == "error"]
    assert not errors


def test_the_planning_notebooks_exist():
    assert set(PLANNING) <= {p.name for p in NOTEBOOKS}


@pytest.mark.parametrize("path", [p for p in NOTEBOOKS if p.name not in PLANNING],
                         ids=lambda p: p.name)
def test_notebook_runs_in_quick_mode(path, tmp_path, monkeypatch):
    run_quick(path, tmp_path, monkeypatch)
