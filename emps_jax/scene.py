"""Host-side geometry: the particles of a scene, built with NumPy.

Every particle sits on one lattice of spacing l0 with centres at (i + 1/2) l0,
so the tank's inner faces lie half a spacing outside the outermost fluid
particles. Solid cells (tank walls, obstacles) are sorted by their depth below
the nearest open cell: the first ``wall_layers`` become WALL particles (with
pressure), the next r_e / l0 become DUMMY particles (number density only), and
deeper ones are dropped because no fluid or wall particle can reach them.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import ndimage

from .config import Config, ConfigError
from .state import Tag


@dataclasses.dataclass(frozen=True)
class SceneParticles:
    """x: (N, d) m; tag: (N,) int8; domain_lo, domain_hi: (d,) m, the box that
    particles must stay in; fluid_height: m, the tallest fluid column above
    the floor (for u_max)."""

    x: np.ndarray
    tag: np.ndarray
    domain_lo: np.ndarray
    domain_hi: np.ndarray
    fluid_height: float

    @property
    def counts(self) -> dict[str, int]:
        return {
            t.name.lower(): int(np.sum(self.tag == t))
            for t in Tag
            if np.any(self.tag == t)
        }


def _cells(size: float, l0: float, where: str) -> int:
    n = round(size / l0)
    if n < 1:
        raise ConfigError(
            f"{where} = {size} m is below one particle spacing l0 = {l0} m"
        )
    return n


def build(cfg: Config) -> SceneParticles:
    """All particles of ``cfg.scene`` at spacing ``cfg.numerics.l0``."""
    s, l0 = cfg.scene, cfg.numerics.l0
    dim = s.dim
    wall_layers = cfg.numerics.wall_layers
    reach = max(
        cfg.numerics.re_density, cfg.numerics.re_gradient, cfg.numerics.re_laplacian
    )
    keep_depth = wall_layers + reach  # in cells
    thick = wall_layers + math.ceil(reach)
    inner = [_cells(s.tank[a], l0, f"scene.tank[{a}]") for a in range(dim)]
    lo = [-thick] * dim
    hi = [n + thick for n in inner]
    if not s.closed_top:
        hi[-1] = inner[-1]
    shape = tuple(h - low for h, low in zip(hi, lo, strict=True))
    axes = [(np.arange(low, h) + 0.5) * l0 for low, h in zip(lo, hi, strict=True)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)

    inside = np.ones(shape, bool)
    for a in range(dim):
        c = centres[..., a]
        inside &= (c > 0) & (c < inner[a] * l0)
    solid = ~inside
    for b in s.obstacles:
        box = np.ones(shape, bool)
        for a in range(dim):
            box &= (centres[..., a] > b.min[a]) & (centres[..., a] < b.max[a])
        solid |= box

    # Depth below the nearest open cell. Outside the grid is solid, except
    # above an open top, where fluid may go.
    pad = [(1, 1)] * dim
    padded = np.pad(solid, pad, constant_values=True)
    if not s.closed_top:
        top = [slice(None)] * dim
        top[-1] = slice(-1, None)
        padded[tuple(top)] = False
    depth = ndimage.distance_transform_edt(padded)[
        tuple(slice(1, -1) for _ in range(dim))
    ]
    wall = solid & (depth <= wall_layers + 1e-9)
    dummy = solid & ~wall & (depth <= keep_depth + 1e-9)

    fluid = np.zeros(shape, bool)
    for b in s.fluid:
        box = np.ones(shape, bool)
        for a in range(dim):
            box &= (centres[..., a] > b.min[a]) & (centres[..., a] < b.max[a])
        fluid |= box
    fluid &= ~solid
    if not fluid.any():
        raise ConfigError(
            "scene.fluid holds no particle at this l0: enlarge the blocks or lower l0"
        )

    x = np.concatenate([centres[fluid], centres[wall], centres[dummy]])
    tag = np.concatenate(
        [
            np.full(fluid.sum(), Tag.FLUID, np.int8),
            np.full(wall.sum(), Tag.WALL, np.int8),
            np.full(dummy.sum(), Tag.DUMMY, np.int8),
        ]
    )
    domain_lo = np.array([low * l0 for low in lo], float)
    domain_hi = np.array([h * l0 for h in hi], float)
    headroom = s.headroom if s.headroom > 0 else s.tank[-1]
    domain_hi[-1] = max(domain_hi[-1], inner[-1] * l0 + headroom)
    height = max(b.max[-1] for b in s.fluid)
    return SceneParticles(x, tag, domain_lo, domain_hi, float(height))
