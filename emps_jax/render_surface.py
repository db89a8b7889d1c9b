"""Shaded pictures of 3D runs, drawn as the seed paper drew its bridge
washout: the fluid as its marching-cubes free surface (``surface.reconstruct``,
level 1/2, mirrored at the tank walls), the fixed solids (floor, end walls,
obstacles, piers) and the rigid bodies as the surfaces of their particles,
each lit by one distant light, off screen (matplotlib's Agg backend: no
display needed).

Colours: water ``WATER_RGB`` (``WATER_ALPHA`` opaque, so that piers and a
submerged deck show through), solids ``SOLID_RGB``, bodies
``render.BODY_RGB``, each times a brightness 0.35 + 0.65 |n . light| of the
triangle's normal n.
The tank's side walls (y outside the tank) are left out so that the flow
inside can be seen; the camera looks from downstream and above
(``ELEVATION``, ``AZIMUTH``). ``SurfacePainter`` has the interface of
``render.Painter`` (``draw``, ``rgb``, ``save``, ``to_pixel``, ``close``), so
``render.render_run`` draws snapshots and animations of either kind.
"""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d import proj3d  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from . import surface  # noqa: E402
from .canvas import BODY_RGB, Canvas  # noqa: E402
from .state import Tag  # noqa: E402

WATER_RGB = (64, 128, 204)
WATER_ALPHA = 0.6  # the water lets piers and a submerged deck show through
SOLID_RGB = (178, 178, 170)
LIGHT = np.array([0.35, -0.55, 0.76])  # towards the light (x, y, z)
ELEVATION, AZIMUTH = 28.0, -62.0  # degrees: from downstream (-y) and above
SPACING = 1.0  # grid spacing of the pictures' surfaces, in l0 (coarser than
# emps surface's 0.5: a quarter of the triangles, no visible difference at
# picture size)


def shaded(points: np.ndarray, cells: np.ndarray, rgb, alpha: float = 1.0):
    """(K, 4) RGBA face colours of triangles ``cells`` (K, 3) of ``points``
    (M, 3): ``rgb`` times 0.35 + 0.65 |n . LIGHT|, opacity ``alpha``."""
    a, b, c = (points[cells[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    light = LIGHT / np.linalg.norm(LIGHT)
    bright = 0.35 + 0.65 * np.abs(n @ light)
    out = np.full((len(cells), 4), float(alpha))
    out[:, :3] = np.clip(bright[:, None] * np.asarray(rgb, float) / 255, 0, 1)
    return out


def _triangles(s: surface.Surface, rgb, alpha: float = 1.0):
    """(K, 3, 3) vertices and (K, 4) shaded colours of a 3D surface."""
    return s.points[s.cells], shaded(s.points, s.cells, rgb, alpha)


class SurfacePainter(Canvas):
    """One matplotlib 3D figure of a 3D run (a ``render.RunView``), redrawn
    frame by frame; ``extent``: (lo, hi) (3,) m of everything drawn."""

    def __init__(
        self,
        view,
        extent,
        width_px: int = 900,
        height_px: int = 560,
        dpi: int = 100,
    ):
        if view.dim != 3:
            raise ValueError("shaded surfaces are drawn for 3D runs only")
        self.view, self.dpi = view, dpi
        lo, hi = (np.asarray(e, float) for e in extent)
        self.lo, self.hi = lo, hi
        l0 = view.l0
        r = (surface.DEFAULT_RADIUS + SPACING) * l0
        self._bounds = (lo - r, hi + r)  # one grid for every frame: one compilation
        self.fig = plt.figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi)
        self.fig.patch.set_facecolor("white")
        ax = self.fig.add_axes((0.0, 0.0, 1.0, 0.93), projection="3d")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.set_box_aspect(tuple(np.maximum(hi - lo, l0)))  # one scale on all axes
        ax.view_init(elev=ELEVATION, azim=AZIMUTH)
        ax.set_axis_off()
        self.ax = ax
        solids = view.solid_x
        self._solids = (
            _triangles(surface.reconstruct(solids, l0, spacing=SPACING), SOLID_RGB)
            if len(solids)
            else None
        )
        self._poly = None
        self.title = self.fig.suptitle("", y=0.97)

    def draw(self, k: int) -> None:
        """Draw frame k of the run: the solids', the water's and the bodies'
        triangles as one collection, so that they are depth-sorted together
        (matplotlib sorts within a collection, not between collections)."""
        if self._poly is not None:
            self._poly.remove()
        fr = self.view.run.frame(k)
        l0 = self.view.l0
        parts = [self._solids]
        fluid = fr.x_of(Tag.FLUID)
        fluid = fluid[np.isfinite(fluid).all(axis=1)]
        if len(fluid):
            s = surface.reconstruct(
                fluid,
                l0,
                spacing=SPACING,
                bounds=self._bounds,
                walls=self.view.tank_walls,
            )
            parts.append(_triangles(s, WATER_RGB, WATER_ALPHA))
        body = fr.x_of(Tag.RIGID)
        if len(body):
            s = surface.reconstruct(body, l0, spacing=SPACING)
            parts.append(_triangles(s, BODY_RGB))
        parts = [p for p in parts if p is not None and len(p[0])]
        if parts:
            self._poly = Poly3DCollection(
                np.concatenate([p[0] for p in parts]),
                facecolors=np.concatenate([p[1] for p in parts]),
                linewidths=0,
            )
            self.ax.add_collection3d(self._poly)
        t = float(self.view.t[k])
        self.title.set_text(f"{self.view.name}  t = {t:.3f} s")
        self.fig.canvas.draw()

    def to_pixel(self, points) -> np.ndarray:
        """(M, 3) positions, m -> (M, 2) float (row, column) of the saved
        image, row 0 at the top (after a ``draw``)."""
        p = np.atleast_2d(np.asarray(points, float))
        x, y, _ = proj3d.proj_transform(p[:, 0], p[:, 1], p[:, 2], self.ax.get_proj())
        disp = self.ax.transData.transform(np.column_stack([x, y]))
        height = self.fig.bbox.height
        return np.column_stack([height - disp[:, 1], disp[:, 0]])


def extent_3d(view, frames) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (3,) m: the solids drawn and every fluid and body particle
    of ``frames``, padded by 1.5 l0."""
    pts = [view.solid_x] if len(view.solid_x) else []
    for k in frames:
        moving = view.run.frame(k).x_of(Tag.FLUID, Tag.RIGID)
        pts.append(moving[np.isfinite(moving).all(axis=1)])
    allx = np.concatenate(pts) if pts else np.zeros((1, 3))
    pad = 1.5 * view.l0
    return allx.min(0) - pad, allx.max(0) + pad


def picture_size(extent, width_px: int) -> tuple[int, int]:
    """(width, height) pixels of a 3D picture of ``extent``: the height
    follows the box's proportions seen from the camera, within 0.45-0.62 of
    the width."""
    lo, hi = extent
    span = np.asarray(hi) - np.asarray(lo)
    ratio = (span[2] + 0.5 * span[1]) / max(span[0] + 0.5 * span[1], 1e-12)
    return width_px, int(math.ceil(width_px * min(max(ratio, 0.45), 0.62)))
