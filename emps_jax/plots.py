"""Quick-look pictures of a run (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .state import Tag  # noqa: E402


def snapshot(
    x: np.ndarray, tag: np.ndarray, p: np.ndarray, t: float, path, title: str = ""
) -> Path:
    """Particles of one frame, fluid coloured by pressure, walls grey. In 3D
    the particles are projected on the x-z plane. Returns the path."""
    path = Path(path)
    fig, ax = plt.subplots(figsize=(8, 3.2), dpi=110)
    vert = x.shape[1] - 1
    solid = (tag == Tag.WALL) | (tag == Tag.DUMMY)
    ax.scatter(x[solid, 0], x[solid, vert], s=1, c="0.6", lw=0)
    body = tag == Tag.RIGID
    if body.any():
        ax.scatter(x[body, 0], x[body, vert], s=2, c="tab:red", lw=0)
    fl = tag == Tag.FLUID
    sc = ax.scatter(x[fl, 0], x[fl, vert], s=2, c=p[fl], cmap="viridis", lw=0)
    fig.colorbar(sc, ax=ax, label="pressure (Pa)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)" if x.shape[1] == 3 else "y (m)")
    ax.set_title(f"{title} t = {t:.3f} s".strip())
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
