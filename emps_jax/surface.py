"""Free surfaces from particles: a smooth fluid indicator on a grid, then
iso-contours (2D, ``skimage.measure.find_contours``) or marching cubes (3D,
``skimage.measure.marching_cubes``), written with meshio.

The field is not the singular MPS weight (4)(5) but a normalised Wendland C2
kernel W of support radius R (default 2 l0), summed over the fluid particles,
each carrying its volume l0^d::

    phi(g) = sum_i l0^d W(|g - x_i|; R),     integral of W over space = 1

so phi is 1 inside the fluid (to the lattice ripple: 0.975 to 1.038 with
R = 2 l0), 0 more than R away from it, and its integral over space is
N l0^d.

Iso-level. The default level is 1/2, for this reason: particles sit at the
centres of cells of side l0 (the tank faces lie l0/2 outside the outermost
row), and for a flat surface the sum over the rows on one side of the plane
through the outer cell faces is, by the kernel's symmetry, exactly half the
sum over the full lattice, i.e. 1/2. So the 1/2 contour passes through the
outer faces of the particles' cells and encloses the particles' own volume
N l0^d wherever the surface is flat. The error comes from curvature (convex
corners and edges are rounded over a distance ~R: about 0.06 R^2 of area per
metre of edge in 3D), from droplets and sheets thinner than ~R (a lone
particle peaks at 0.56 in 2D and 0.42 in 3D), and from compression (the
weakly compressible fluid fills a little less than N l0^d).
``level="volume"`` instead bisects for the level whose surface encloses N l0^d
exactly (the price: a level that moves with the flow and hides those errors).

Walls. The grid is padded by R plus a cell beyond the particles, so phi is 0
on its faces and every contour closes. Without ``walls``, fluid against a wall
is treated like a free surface: the particles stop l0/2 short of the wall
face, phi falls to 1/2 on the face, and the contour closes along the face
through the wall region; the volume stays right, but where two walls meet (the
floor and an end wall) and where the free surface meets a wall the contour is
rounded as at a convex corner. With ``walls=Walls(...)`` (the tank, read from a
run by ``Walls.from_run``; what ``run_surfaces`` and ``emps render`` use), the
particles within R of a wall are mirrored across it (mirrors of mirrors at
edges and corners), phi is set to 0 behind the wall, and the grid nodes lie
l0/4 either side of each wall face: the contour then runs along the wall faces
and meets them square. On a coarse 3D dam break (a/l0 = 5) this takes the
volume error from -4.7 % to -1.6 %.

Units: positions and lengths in metres, measures in m^2 (2D) or m^3 (3D).
"""

from __future__ import annotations

import dataclasses
import math
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

DEFAULT_RADIUS = 2.0  # kernel support radius, in l0
DEFAULT_SPACING = 0.5  # grid spacing, in l0


def wendland(r, radius: float, dim: int):
    """Wendland C2 kernel of support ``radius`` (m), normalised to unit integral
    in ``dim`` = 2 or 3 dimensions. r: distances, m (any shape); returns 1/m^d."""
    q = r / radius
    norm = (
        7.0 / (math.pi * radius**2) if dim == 2 else 21.0 / (2.0 * math.pi * radius**3)
    )
    t = jnp.clip(1.0 - q, 0.0, None)
    return norm * t**4 * (4.0 * q + 1.0)


@dataclasses.dataclass(frozen=True)
class Field:
    """A scalar field on a regular grid.

    values: (G_1, ..., G_d) array, values[i, j(, k)] at origin + (i, j(, k)) * spacing.
    origin: (d,) m, the first grid node.  spacing: m.  l0: particle spacing, m.
    n_particles: fluid particles summed into the field.
    """

    values: np.ndarray
    origin: np.ndarray
    spacing: float
    l0: float
    n_particles: int

    @property
    def dim(self) -> int:
        return self.values.ndim

    @property
    def particle_measure(self) -> float:
        """N l0^d, m^d: the particles' own area (2D) or volume (3D)."""
        return self.n_particles * self.l0**self.dim

    def nodes(self) -> np.ndarray:
        """(G_1, ..., G_d, d) positions of the grid nodes, m."""
        axes = [
            self.origin[a] + self.spacing * np.arange(n)
            for a, n in enumerate(self.values.shape)
        ]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)


@dataclasses.dataclass(frozen=True)
class Surface:
    """An iso-surface (3D) or iso-contours (2D) of a ``Field``.

    points: (M, d) m.  cells: (K, 3) int triangles (3D) or (K, 2) int line
    segments (2D), indices into ``points``, oriented consistently (so that
    ``enclosed_measure`` can sum signed areas or volumes).
    contours: 2D only, closed polylines (L_k + 1, 2) m with last == first.
    level: the iso-level of ``field``.
    """

    points: np.ndarray
    cells: np.ndarray
    level: float
    field: Field
    contours: tuple[np.ndarray, ...] = ()

    @property
    def dim(self) -> int:
        return self.points.shape[1]

    def measure(self) -> float:
        """Enclosed area (2D, m^2) or volume (3D, m^3); see ``enclosed_measure``."""
        return enclosed_measure(self)

    def to_meshio(self):
        """A ``meshio.Mesh``: triangles (3D) or lines (2D, z = 0 added)."""
        import meshio

        pts = self.points
        if self.dim == 2:
            pts = np.column_stack([pts, np.zeros(len(pts))])
            return meshio.Mesh(pts, [("line", self.cells.astype(np.int32))])
        return meshio.Mesh(pts, [("triangle", self.cells.astype(np.int32))])

    def write(self, path) -> Path:
        """Write with meshio; the format follows the suffix (``.ply``, ``.vtk``,
        ``.vtu``, ...). PLY holds no line cells: use ``.vtk`` or ``.vtu`` in 2D."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.to_meshio().write(path)
        return path


def grid_bounds(
    x: np.ndarray,
    l0: float,
    radius: float = DEFAULT_RADIUS,
    spacing: float = DEFAULT_SPACING,
) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi), (d,) m each: the box of the particles ``x`` (N, d) padded by
    the kernel radius plus one grid cell, so that the field is 0 on the box's
    faces and every contour closes. Pass the union over frames to
    ``density_field(bounds=...)`` to keep one grid (one compilation) per run."""
    x = np.asarray(x, float)
    pad = (radius + spacing) * l0
    return x.min(axis=0) - pad, x.max(axis=0) + pad


@dataclasses.dataclass(frozen=True)
class Walls:
    """The tank: walls on the faces of the inner box [0, size] (m), the top
    face only where ``closed_top``; the side walls reach up to size[-1].
    Obstacles, piers and bodies are not walls here (the field falls off
    beside them as at a free surface)."""

    size: tuple[float, ...]
    closed_top: bool = False

    def planes(self):
        """(axis, face (m), +1 for a face below the fluid / -1 above, top of the
        wall (m) or inf): the floor first, so that side-wall mirrors see the
        floor's ghosts (edges and corners come out right)."""
        d = len(self.size)
        vert = d - 1
        out = [(vert, 0.0, 1, math.inf)]
        if self.closed_top:
            out.append((vert, float(self.size[vert]), -1, math.inf))
        for a in range(vert):
            out.append((a, 0.0, 1, float(self.size[vert])))
            out.append((a, float(self.size[a]), -1, float(self.size[vert])))
        return out

    @classmethod
    def from_run(cls, run) -> Walls | None:
        """The tank of a run (an ``io.Run``, an open run file or a path): its
        configuration's ``scene.tank``, rounded to whole cells as
        ``scene.build`` does, checked against its wall particles: None when
        the configuration does not load or the first wall layer is not found
        l0/2 outside each face."""
        from . import io
        from .state import Tag

        with io.reading(run) as run:
            try:
                scene = run.config.scene
            except io.RunFileError:
                return None
            l0 = run.l0
            if len(scene.tank) != run.dim or run.n_frames == 0:
                return None
            walls = cls(tuple(round(t / l0) * l0 for t in scene.tank), scene.closed_top)
            x = run.frame(0).x[run.tag == Tag.WALL]
        for a, face, side, _ in walls.planes():
            if not np.any(np.abs(x[:, a] - (face - side * l0 / 2)) < 0.1 * l0):
                return None
        return walls


def mirror(x: np.ndarray, walls: Walls, reach: float) -> np.ndarray:
    """x (N, d) m and its mirror images across the wall planes, for the
    particles within ``reach`` (m) of a plane (and below the wall's top):
    (N + G, d). Mirrors of mirrors make the edges and corners of the tank."""
    x = np.asarray(x, float)
    vert = x.shape[1] - 1
    for a, face, side, top in walls.planes():
        gap = side * (x[:, a] - face)
        near = (gap < reach) & (gap > -reach) & (x[:, vert] < top)
        ghost = x[near].copy()
        ghost[:, a] = 2 * face - ghost[:, a]
        x = np.concatenate([x, ghost])
    return x


def _outside(nodes: np.ndarray, walls: Walls) -> np.ndarray:
    """(G..., d) nodes -> (G...) bool: behind a wall (where the field is 0)."""
    out = np.zeros(nodes.shape[:-1], bool)
    vert = nodes.shape[-1] - 1
    for a, face, side, top in walls.planes():
        out |= (side * (nodes[..., a] - face) < 0) & (nodes[..., vert] < top)
    return out


@partial(jax.jit, static_argnames=("shape", "reach", "dim"))
def _splat(x, volume, origin, spacing, radius, shape, reach, dim):
    """Sum volume_i W(|g - x_i|) onto the grid by scattering each particle onto
    the (2 reach + 1)^d nodes around its nearest node, one stencil offset at a
    time (memory O(N + grid)). volume: (N,) m^d (0 for padding)."""
    base = jnp.round((x - origin) / spacing).astype(jnp.int32)  # (N, d)
    rng = jnp.arange(-reach, reach + 1, dtype=jnp.int32)
    offsets = jnp.stack(jnp.meshgrid(*([rng] * dim), indexing="ij"), -1)
    offsets = offsets.reshape(-1, dim)

    def one(grid, off):
        idx = base + off
        g = origin + idx.astype(x.dtype) * spacing
        r = jnp.linalg.norm(x - g, axis=1)
        w = volume * wendland(r, radius, dim)
        # off the grid: dropped (negative indices would otherwise wrap round)
        inside = jnp.all((idx >= 0) & (idx < jnp.asarray(shape)), axis=1)
        idx = jnp.clip(idx, 0, jnp.asarray(shape) - 1)
        return grid.at[tuple(idx.T)].add(jnp.where(inside, w, 0.0)), None

    grid, _ = jax.lax.scan(one, jnp.zeros(shape, x.dtype), offsets)
    return grid


def density_field(
    x,
    l0: float,
    *,
    radius: float = DEFAULT_RADIUS,
    spacing: float = DEFAULT_SPACING,
    bounds: tuple | None = None,
    walls: Walls | None = None,
) -> Field:
    """The fluid indicator phi on a grid (module docstring), computed in JAX.

    x: (N, d) m, fluid particle positions (d = 2 or 3).  l0: particle spacing, m.
    radius: kernel support, in l0.  spacing: grid spacing, in l0.
    bounds: (lo, hi) of the grid, m (default ``grid_bounds(x, ...)``); particles
    outside it add nothing.  walls: the tank (``Walls``), or None: with walls,
    the particles near a wall are mirrored across it and phi is set to 0
    behind it, on a grid whose nodes lie l0/4 either side of every wall face,
    so that the 1/2 contour runs along the wall faces and meets them square.
    """
    x = np.asarray(x)
    dim = x.shape[1]
    if dim not in (2, 3):
        raise ValueError(f"positions must be (N, 2) or (N, 3), got {x.shape}")
    lo, hi = grid_bounds(x, l0, radius, spacing) if bounds is None else bounds
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    h = spacing * l0
    n_fluid = int(x.shape[0])
    if walls is not None:
        # faces lie at multiples of l0 = multiples of 2h: nodes at (j + 1/2) h
        lo = (np.floor(lo / h - 0.5) + 0.5) * h
        x = mirror(x, walls, radius * l0)
    shape = tuple(int(n) for n in np.ceil((hi - lo) / h).astype(int) + 1)
    reach = math.ceil(radius / spacing)
    dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    # pad to a power of two so that frames with other ghost counts reuse the
    # compiled scatter; padding has zero volume
    size = 1 << max(int(len(x)) - 1, 1).bit_length()
    xp = np.full((size, dim), lo - 4 * radius * l0)
    xp[: len(x)] = x
    vol = np.zeros(size)
    vol[: len(x)] = l0**dim
    values = np.array(  # a writable copy
        _splat(
            jnp.asarray(xp, dtype),
            jnp.asarray(vol, dtype),
            jnp.asarray(lo, dtype),
            h,
            radius * l0,
            shape,
            reach,
            dim,
        ),
        float,
    )
    field = Field(values, lo, h, float(l0), n_fluid)
    if walls is not None:
        values[_outside(field.nodes(), walls)] = 0.0
    return field


def _contours_2d(field: Field, level: float) -> tuple[np.ndarray, np.ndarray, tuple]:
    from skimage import measure

    lines = measure.find_contours(field.values, level)
    points, cells, closed = [], [], []
    start = 0
    for c in lines:
        ring = c[:-1] if np.allclose(c[0], c[-1]) else c  # open ones closed by a chord
        if len(ring) < 2:
            continue
        xy = field.origin + field.spacing * ring
        m = len(xy)
        points.append(xy)
        k = np.arange(m)
        cells.append(np.column_stack([k, (k + 1) % m]) + start)
        closed.append(np.vstack([xy, xy[:1]]))
        start += m
    if not points:
        return np.zeros((0, 2)), np.zeros((0, 2), int), ()
    return np.concatenate(points), np.concatenate(cells), tuple(closed)


def _surface_3d(field: Field, level: float) -> tuple[np.ndarray, np.ndarray]:
    from skimage import measure

    if not field.values.min() < level < field.values.max():
        return np.zeros((0, 3)), np.zeros((0, 3), int)
    verts, faces, _, _ = measure.marching_cubes(
        field.values, level, spacing=(field.spacing,) * 3
    )
    return verts + field.origin, faces.astype(np.int64)


def surface_of(field: Field, level: float = 0.5) -> Surface:
    """The ``level`` iso-contours (2D) or iso-surface (3D) of ``field``."""
    if field.dim == 2:
        pts, cells, closed = _contours_2d(field, level)
        return Surface(pts, cells, float(level), field, closed)
    pts, cells = _surface_3d(field, level)
    return Surface(pts, cells, float(level), field)


def enclosed_measure(surface: Surface) -> float:
    """Area (2D, m^2) or volume (3D, m^3) enclosed by a closed surface: the
    shoelace sum over the segments, or the divergence theorem over the
    triangles (sum of det[v0, v1, v2] / 6). Signed sums, so holes and bubbles
    (oriented the other way by the contouring) are subtracted; the sign of
    the total is dropped."""
    p, c = surface.points, surface.cells
    if len(c) == 0:
        return 0.0
    if surface.dim == 2:
        a, b = p[c[:, 0]], p[c[:, 1]]
        return abs(0.5 * float(np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1])))
    v0, v1, v2 = p[c[:, 0]], p[c[:, 1]], p[c[:, 2]]
    return abs(float(np.sum(np.einsum("ij,ij->i", v0, np.cross(v1, v2)))) / 6.0)


def level_for_measure(
    field: Field, target: float | None = None, iters: int = 40
) -> float:
    """The iso-level whose surface encloses ``target`` (default N l0^d), by
    bisection on (0, max phi): the enclosed measure falls as the level rises."""
    target = field.particle_measure if target is None else target
    lo, hi = 1e-6, float(field.values.max()) * (1 - 1e-6)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if enclosed_measure(surface_of(field, mid)) > target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def reconstruct(
    x,
    l0: float,
    *,
    level: float | str = 0.5,
    radius: float = DEFAULT_RADIUS,
    spacing: float = DEFAULT_SPACING,
    bounds: tuple | None = None,
    walls: Walls | None = None,
) -> Surface:
    """The free surface of fluid particles at ``x`` (N, d) m, spacing ``l0`` m.

    level: iso-level of phi (default 1/2, see the module docstring), or
    ``"volume"`` for the level that encloses N l0^d. radius, spacing: kernel
    support and grid spacing in l0. bounds: fixed grid box (lo, hi) in m.
    walls: the tank (``Walls``, e.g. ``Walls.from_run(run)``), or None to treat
    walls like free surfaces. ``reconstruct(x, l0).measure()`` is the
    enclosed area or volume.
    """
    field = density_field(
        x, l0, radius=radius, spacing=spacing, bounds=bounds, walls=walls
    )
    if level == "volume":
        level = level_for_measure(field)
    elif isinstance(level, str):
        raise ValueError(f"level must be a number or 'volume', got {level!r}")
    return surface_of(field, float(level))


def run_surfaces(
    run_path,
    frames=None,
    out_dir=None,
    *,
    level: float | str = 0.5,
    radius: float = DEFAULT_RADIUS,
    spacing: float = DEFAULT_SPACING,
    progress: bool = False,
    fmt: str | None = None,
    walls: bool = True,
) -> list[dict]:
    """Reconstruct and write the free surface of frames of a run file.

    run_path: the run file (or an ``io.Run``).  frames: frame indices
    (default all).  out_dir: where the meshes go (default ``surfaces/``
    beside the run file): ``surface_<frame>.ply`` (3D) or ``.vtk`` (2D,
    line cells), plus ``surfaces.h5`` and ``surfaces.xdmf``
    (all frames, for ParaView). One grid box (the union over the frames) so the
    field compiles once. walls: mirror the fluid at the run's tank walls
    (``Walls.from_run``; skipped when they are not found). Returns one dict
    per frame: frame, t (s), path, measure and particle_measure (m^d), level.
    """
    from . import io, xdmf
    from .selection import check_frames
    from .state import Tag

    with io.reading(run_path) as run:
        run_path = run.path
        frames = list(range(run.n_frames)) if frames is None else list(frames)
        frames = check_frames(frames, run.n_frames, run_path)
        l0, dim = run.l0, run.dim
        fluid = run.tag == Tag.FLUID
        # each frame's fluid: not the particles dropped by then
        xs = {k: run.frame(k).x_of(Tag.FLUID) for k in frames}
        tank = Walls.from_run(run) if walls else None
        times = {k: float(run.times[k]) for k in frames}
    out_dir = Path(out_dir) if out_dir is not None else run_path.parent / "surfaces"
    if not fluid.any():
        raise ValueError(f"{run_path} has no fluid particles to make a surface of")
    allx = np.concatenate([x for x in xs.values()])
    allx = allx[np.isfinite(allx).all(axis=1)]
    bounds = grid_bounds(allx, l0, radius, spacing)
    suffix = fmt or (".ply" if dim == 3 else ".vtk")
    out_dir.mkdir(parents=True, exist_ok=True)
    results, series = [], []
    it = frames
    if progress:
        from tqdm import tqdm

        it = tqdm(frames, desc="surfaces", unit="frame")
    for k in it:
        x = xs[k][np.isfinite(xs[k]).all(axis=1)]
        s = reconstruct(
            x,
            l0,
            level=level,
            radius=radius,
            spacing=spacing,
            bounds=bounds,
            walls=tank,
        )
        path = s.write(out_dir / f"surface_{k:06d}{suffix}")
        series.append((k, times[k], s))
        results.append(
            dict(
                frame=k,
                t=times[k],
                path=path,
                measure=s.measure(),
                particle_measure=len(xs[k]) * l0**dim,
                level=s.level,
            )
        )
    xdmf.write_surface_series(out_dir, series)
    return results
