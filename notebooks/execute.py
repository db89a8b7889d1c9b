"""Execute the notebooks at the small size and save them with their outputs,
so that a code host shows their plots:

    python notebooks/execute.py            # all three (a few minutes on 2 cores)
    python notebooks/execute.py 01_rollout.ipynb

``tests/test_notebooks.py`` executes them again and checks the committed
copies carry outputs for every code cell."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import nbclient
import nbformat

HERE = Path(__file__).resolve().parent


def execute(path: Path) -> float:
    """Run ``path`` top to bottom in its own kernel at the small size and
    write it back with its outputs (the kernel's inline backend, so that
    the plots are kept as images); returns the wall time, s."""
    os.environ["EMPS_NOTEBOOK_SIZE"] = "small"
    nb = nbformat.read(path, as_version=4)
    t0 = time.perf_counter()
    nbclient.NotebookClient(
        nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": HERE}}
    ).execute()
    nbformat.write(nb, path)
    return time.perf_counter() - t0


if __name__ == "__main__":
    names = sys.argv[1:] or sorted(p.name for p in HERE.glob("*.ipynb"))
    for name in names:
        print(f"{name}: {execute(HERE / name):.0f} s", flush=True)
