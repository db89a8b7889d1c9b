"""The notebooks run top to bottom at the small size (EMPS_NOTEBOOK_SIZE=small),
each in its own kernel (nbclient); a cell that raises fails the test."""

import os
import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def test_there_are_three_notebooks():
    names = [p.name for p in NOTEBOOKS]
    print(names)
    assert names == [
        "01_rollout.ipynb",
        "02_girder_sensitivity.ipynb",
        "03_wave_height_batch.ipynb",
    ]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_at_the_small_size(path, monkeypatch):
    monkeypatch.setenv("EMPS_NOTEBOOK_SIZE", "small")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    t0 = time.perf_counter()
    client = nbclient.NotebookClient(
        nb,
        timeout=600,
        kernel_name="python3",
        resources={"metadata": {"path": path.parent}},
    )
    client.execute()
    wall = time.perf_counter() - t0
    text = "".join(
        o.get("text", "")
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.get("outputs", [])
    )
    print(f"\n{path.name}: {wall:.1f} s\n{text[-1500:]}")
    assert "size: small" in text
    assert os.environ["EMPS_NOTEBOOK_SIZE"] == "small"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_committed_notebooks_carry_their_outputs(path):
    """Every code cell of the committed copy was executed, in order, and the
    notebook holds at least one plot, so a code host shows it (refresh with
    ``python notebooks/execute.py``)."""
    nb = nbformat.read(path, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code" and c.source.strip()]
    counts = [c.get("execution_count") for c in code]
    assert None not in counts, f"{path.name}: run python notebooks/execute.py"
    assert counts == sorted(counts)
    images = [
        o
        for c in code
        for o in c.get("outputs", [])
        if "image/png" in o.get("data", {})
    ]
    assert images, f"{path.name} shows no plot"
    errors = [o for c in code for o in c.get("outputs", []) if o.output_type == "error"]
    assert errors == []
