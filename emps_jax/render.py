"""Pictures of a run file: PNG snapshots, a GIF animation and force histories.

Snapshots show fluid particles coloured by pressure (Pa) or speed (m/s) with
the ``viridis`` map, wall and dummy particles (tank, obstacles, piers) grey
(``WALL_RGB``), rigid-body particles red (``BODY_RGB``), and in 2D the free
surface (``surface.reconstruct``, level 1/2, mirrored at the tank walls) as a
magenta line. 3D runs are
projected on the x-z plane, nearest particles (smallest y) on top, without the
tank's side walls (they would cover the picture). Colour limits are shared by
all frames of one call: 0 to the largest 99th percentile over the frames.
Walls are squares of side l0 (they sit on the lattice); fluid and body
particles are discs of diameter 1.5 l0, so that a disordered fluid or a rotated
body reads as a continuous region (the discs reach 0.25 l0 past the free
surface). The axes have one scale in x and z (metres), and
``Painter.to_pixel`` maps positions to pixel rows and columns of the saved PNG
(the test uses it).
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

from . import io, surface  # noqa: E402
from .canvas import BODY_RGB, WALL_RGB, Canvas  # noqa: E402
from .selection import check_frames  # noqa: E402
from .state import Tag  # noqa: E402

CMAP = "viridis"
SURFACE_COLOR = (
    "magenta"  # the free-surface line (2D); not in viridis, not the bodies' red
)
COLORS = ("pressure", "speed")
STYLES = ("particles", "surface")
_LABEL = {"pressure": "pressure (Pa)", "speed": "speed (m/s)"}


class RunView:
    """What every picture of one run needs, read once from ``run`` (an
    ``io.Run``, an open run file or a path, which then stays open with the
    view): tag (N,), l0 (m), dim, t (F,) s, the case name, the tank size and
    the projection (x and the vertical axis)."""

    def __init__(self, run, path=None):
        self.run = run if isinstance(run, io.Run) else io.Run(run)
        self.path = Path(path) if path is not None else self.run.path
        self.tag = self.run.tag
        self.l0 = self.run.l0
        self.dim = self.run.dim
        self.t = self.run.times
        self.n_frames = self.run.n_frames
        try:
            cfg = self.run.config
            self.name, self.tank = cfg.name, cfg.scene.tank
        except io.RunFileError:
            self.name, self.tank = self.path.stem, None
        self.has_bodies = bool(self.run.bodies)
        self.vert = self.dim - 1
        solid = (self.tag == Tag.WALL) | (self.tag == Tag.DUMMY)
        x0 = (
            self.run.frame(0).x
            if self.n_frames
            else np.zeros((len(self.tag), self.dim))
        )
        if self.dim == 3 and self.tank is not None:
            # leave out the side walls (y outside the tank), keep floor, ends, piers
            y = x0[:, 1]
            solid &= (y > 0) & (y < float(self.tank[1]))
        self.solid_x = x0[solid]  # (M, d) m, the walls drawn
        self.walls = self._project(self.solid_x)
        self.tank_walls = surface.Walls.from_run(self.run)  # for the free surface

    def _project(self, x: np.ndarray) -> np.ndarray:
        """(M, d) -> (M, 2): x and the vertical axis."""
        return np.column_stack([x[:, 0], x[:, self.vert]])

    def frame(self, k: int, color: str = "pressure") -> dict:
        """Frame k: fluid (M, 2) plotted positions, their colour values, the
        fluid positions (M, d) for the surface, the bodies' (B, 2) positions."""
        fr = self.run.frame(k)
        fluid = fr.tag == Tag.FLUID  # not the particles dropped by frame k
        xf = fr.x[fluid]
        if color == "pressure":
            val = fr.p[fluid]
        else:
            val = np.linalg.norm(fr.v[fluid], axis=-1)
        ok = np.isfinite(xf).all(axis=1)
        out = {"t": float(self.t[k]), "fluid_x": xf[ok], "value": np.asarray(val)[ok]}
        xb = fr.x_of(Tag.RIGID)
        if self.dim == 3:  # nearest (smallest y) drawn last, on top
            order = np.argsort(-out["fluid_x"][:, 1])
            out["fluid_x"], out["value"] = out["fluid_x"][order], out["value"][order]
            xb = xb[np.argsort(-xb[:, 1])]
        out["fluid"] = self._project(out["fluid_x"])
        out["body"] = self._project(xb)
        return out

    def extent(self, frames) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) (2,) m: the walls and every fluid and body particle of
        ``frames``, padded by 1.5 l0."""
        lo = np.full(2, np.inf)
        hi = np.full(2, -np.inf)
        if len(self.walls):
            lo, hi = self.walls.min(0), self.walls.max(0)
        for k in frames:
            p = self._project(self.run.frame(k).x_of(Tag.FLUID, Tag.RIGID))
            p = p[np.isfinite(p).all(axis=1)]
            if len(p):
                lo, hi = np.minimum(lo, p.min(0)), np.maximum(hi, p.max(0))
        pad = 1.5 * self.l0
        return lo - pad, hi + pad

    def value_limit(self, frames, color: str) -> float:
        """Top of the colour scale: the largest 99th percentile over frames."""
        top = 0.0
        for k in frames:
            v = self.frame(k, color)["value"]
            if len(v):
                top = max(top, float(np.nanpercentile(v, 99)))
        return top if top > 0 else 1.0


class Painter(Canvas):
    """One matplotlib figure, redrawn frame by frame.

    width_px: width of the plot area, pixels (the height follows from the
    extent at one scale, at most ``max_height_px``). The figure has a fixed
    layout, so pixel positions do not move between frames.
    """

    def __init__(
        self,
        view: RunView,
        extent,
        color: str = "pressure",
        vmax: float | None = None,
        width_px: int = 900,
        max_height_px: int = 560,
        dpi: int = 100,
        free_surface: bool = True,
    ):
        if color not in COLORS:
            raise ValueError(f"color must be one of {', '.join(COLORS)}, got {color!r}")
        self.view, self.color, self.dpi = view, color, dpi
        lo, hi = (np.asarray(e, float) for e in extent)
        self.lo, self.hi = lo, hi
        span = hi - lo
        scale = width_px / span[0]
        if scale * span[1] > max_height_px:
            scale = max_height_px / span[1]
        self.scale = scale  # pixels per metre
        w, h = scale * span[0], scale * span[1]
        left, right, bottom, top = 80, 105, 48, 30
        fw, fh = math.ceil(w + left + right), math.ceil(h + bottom + top)
        self.fig = plt.figure(figsize=(fw / dpi, fh / dpi), dpi=dpi)
        self.fig.patch.set_facecolor("white")
        ax = self.fig.add_axes((left / fw, bottom / fh, w / fw, h / fh))
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)" if view.dim == 3 else "y (m)")
        self.ax = ax
        l0_pt = view.l0 * scale * 72.0 / dpi
        # walls, on the lattice: squares of side l0 ("s": side sqrt(s) points);
        # fluid and bodies (which rotate): discs of diameter 1.5 l0, so no gaps
        square = dict(
            marker="s", s=(1.02 * l0_pt) ** 2, linewidths=0, edgecolors="none"
        )
        disc = dict(marker="o", s=(1.5 * l0_pt) ** 2, linewidths=0, edgecolors="none")
        if len(view.walls):
            ax.scatter(
                view.walls[:, 0],
                view.walls[:, 1],
                c=[np.array(WALL_RGB) / 255],
                **square,
            )
        self.fluid = ax.scatter(
            [], [], c=[], cmap=CMAP, vmin=0.0, vmax=vmax or 1.0, **disc
        )
        self.body = ax.scatter([], [], c=[np.array(BODY_RGB) / 255], **disc)
        self.surface = None
        if free_surface and view.dim == 2:
            self.surface = LineCollection([], colors=SURFACE_COLOR, linewidths=1.0)
            ax.add_collection(self.surface)
        cax = self.fig.add_axes(((left + w + 14) / fw, bottom / fh, 14 / fw, h / fh))
        self.fig.colorbar(self.fluid, cax=cax, label=_LABEL[color])
        self.title = ax.set_title("")
        self._bounds = None

    def draw(self, k: int) -> None:
        """Draw frame k of the run."""
        fr = self.view.frame(k, self.color)
        self.fluid.set_offsets(fr["fluid"])
        self.fluid.set_array(fr["value"])
        self.body.set_offsets(fr["body"] if len(fr["body"]) else np.zeros((0, 2)))
        if self.surface is not None and len(fr["fluid_x"]):
            if self._bounds is None:  # one grid per painter: one compilation
                r = surface.DEFAULT_RADIUS + surface.DEFAULT_SPACING
                self._bounds = (self.lo - r * self.view.l0, self.hi + r * self.view.l0)
            s = surface.reconstruct(
                fr["fluid_x"],
                self.view.l0,
                bounds=self._bounds,
                walls=self.view.tank_walls,
            )
            self.surface.set_segments(list(s.contours))
        self.title.set_text(f"{self.view.name}  t = {fr['t']:.3f} s")
        self.fig.canvas.draw()

    def to_pixel(self, points) -> np.ndarray:
        """(M, 2) plotted positions (x, vertical), m -> (M, 2) float (row, column)
        of the saved image, row 0 at the top."""
        disp = self.ax.transData.transform(np.atleast_2d(points))
        height = self.fig.bbox.height
        return np.column_stack([height - disp[:, 1], disp[:, 0]])


def default_snapshots(n_frames: int, count: int = 5) -> list[int]:
    """``count`` frames evenly spread from the first to the last."""
    return sorted({int(round(k)) for k in np.linspace(0, n_frames - 1, count)})


def force_history(view: RunView, path) -> Path | None:
    """Force (13) and torque (14) on each body against time, PNG; None when the
    run has no bodies. 2D: F_x, F_y (N per metre of depth) and the torque about
    z (N m/m); 3D: all components (N, N m)."""
    if not view.has_bodies:
        return None
    t = view.t
    force = view.run.bodies["force"][: view.n_frames]
    torque = view.run.bodies["torque"][: view.n_frames]
    comps = ("x", "y") if view.dim == 2 else ("x", "y", "z")
    tcomps = (2,) if view.dim == 2 else (0, 1, 2)
    unit = " per metre of depth" if view.dim == 2 else ""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5), dpi=100, sharex=True)
    for b in range(force.shape[1]):
        tag = f"body {b} " if force.shape[1] > 1 else ""
        for i, c in enumerate(comps):
            a1.plot(t, force[:, b, i], lw=1, label=f"{tag}F_{c}")
        for i in tcomps:
            a2.plot(t, torque[:, b, i], lw=1, label=f"{tag}T_{'xyz'[i]}")
    a1.set_ylabel("force (N)" if view.dim == 3 else "force (N/m)")
    a2.set_ylabel("torque (N m)" if view.dim == 3 else "torque (N m/m)")
    a2.set_xlabel("t (s)")
    a1.set_title(f"{view.name}: fluid force and torque on the bodies{unit}")
    for a in (a1, a2):
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc="best")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def render_run(
    run_path,
    out_dir=None,
    frames=None,
    *,
    color: str = "pressure",
    animation: bool = True,
    animation_frames=None,
    fps: float = 10.0,
    width_px: int = 900,
    gif_width_px: int = 560,
    progress: bool = False,
    style: str | None = None,
) -> dict:
    """Render a run file (a path or an ``io.Run``).

    style: "particles" (coloured by ``color``) or "surface" (3D only: the
    shaded marching-cubes pictures of ``render_surface``); default: surface
    in 3D, particles in 2D.

    frames: snapshot frames (default 5 spread over the run); the animation
    runs over ``animation_frames`` (default: ``frames`` when more than one was
    given, else every frame, thinned to at most 100). Writes into ``out_dir``
    (default ``render/`` beside the run): ``frame_<k>.png``, ``animation.gif``
    and ``forces.png`` (runs with bodies). Returns {"snapshots": [paths],
    "animation": path or None, "forces": path or None}.
    """
    if color not in COLORS:
        raise ValueError(f"color must be one of {', '.join(COLORS)}, got {color!r}")
    if style not in (None, *STYLES):
        raise ValueError(f"style must be one of {', '.join(STYLES)}, got {style!r}")
    with io.reading(run_path) as run:
        view = RunView(run)
        style = style or ("surface" if view.dim == 3 else "particles")
        if style == "surface" and view.dim != 3:
            raise ValueError(
                f"{run.path} is a 2D run: --style surface draws 3D runs "
                "(2D pictures show the free surface as a line)"
            )
        run_path = run.path
        if out_dir is None:
            out_dir = run_path.parent / "render"
        out_dir = Path(out_dir)
        n = view.n_frames
        if frames is None:
            snaps = default_snapshots(n) if n else []
        else:
            snaps = check_frames(frames, n, run_path)
        if animation_frames is not None:
            anim = check_frames(animation_frames, n, run_path)
        elif frames is not None and len(snaps) > 1:
            anim = snaps
        else:
            anim = list(range(0, n, max(1, math.ceil(n / 100))))
        if not snaps:
            check_frames([0], n, run_path)  # the "no frames" message
        anim = anim if animation and len(anim) > 1 else []
        drawn = sorted(set(snaps) | set(anim))
        if style == "surface":
            from . import render_surface

            extent = render_surface.extent_3d(view, drawn)

            def painter_of(width):
                w, h = render_surface.picture_size(extent, width)
                return render_surface.SurfacePainter(view, extent, w, h)
        else:
            extent = view.extent(drawn)
            vmax = view.value_limit(drawn, color)

            def painter_of(width):
                return Painter(view, extent, color, vmax, width_px=width)

        todo = len(snaps) + len(anim)
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=todo, desc="render", unit="frame")
        out: dict = {"snapshots": [], "animation": None, "forces": None}
        painter = painter_of(width_px)
        try:
            for k in snaps:
                painter.draw(k)
                out["snapshots"].append(painter.save(out_dir / f"frame_{k:06d}.png"))
                if bar:
                    bar.update()
        finally:
            painter.close()
        if anim:
            from PIL import Image

            painter = painter_of(gif_width_px)
            images = []
            try:
                for k in anim:
                    painter.draw(k)
                    images.append(
                        Image.fromarray(painter.rgb()).convert(
                            "P", palette=Image.Palette.ADAPTIVE, colors=128
                        )
                    )
                    if bar:
                        bar.update()
            finally:
                painter.close()
            path = out_dir / "animation.gif"
            out_dir.mkdir(parents=True, exist_ok=True)
            images[0].save(
                path,
                save_all=True,
                append_images=images[1:],
                duration=int(round(1000 / fps)),
                loop=0,
                optimize=True,
            )
            out["animation"] = path
        if bar:
            bar.close()
        out["forces"] = force_history(view, out_dir / "forces.png")
    return out
