"""The planning notebooks run top to bottom in quick mode (a file of their own, so that
pytest-xdist's ``--dist loadfile`` can run them beside the other notebooks)."""

import pytest

from tests.test_notebooks import NOTEBOOKS, PLANNING, run_quick


@pytest.mark.parametrize("path", [p for p in NOTEBOOKS if p.name in PLANNING],
                         ids=lambda p: p.name)
def test_notebook_runs_in_quick_mode(path, tmp_path, monkeypatch):
    run_quick(path, tmp_path, monkeypatch)
