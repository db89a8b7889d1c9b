"""What the pictures of ``render`` (particles) and ``render_surface``
(shaded 3D surfaces) share: the colours of walls and bodies, and a figure's
image, PNG and closing (``Canvas``)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

WALL_RGB = (153, 153, 153)  # matplotlib "0.6"
BODY_RGB = (214, 39, 40)  # matplotlib "tab:red"


class Canvas:
    """What every painter's figure ``fig`` (at ``dpi``) gives: the image of
    the last drawn frame, a PNG of it, and closing."""

    fig: plt.Figure
    dpi: int

    def rgb(self) -> np.ndarray:
        """(H, W, 3) uint8 image of the last drawn frame."""
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def save(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.fig.savefig(path, dpi=self.dpi)
        return path

    def close(self) -> None:
        plt.close(self.fig)
