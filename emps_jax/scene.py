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

from . import kernels
from .config import Config, ConfigError
from .state import Tag


@dataclasses.dataclass(frozen=True)
class SceneParticles:
    """x: (N, d) m; tag: (N,) int8; domain_lo, domain_hi: (d,) m, the box that
    particles must stay in; fluid_height: m, the tallest fluid column above
    the floor (for u_max); body: (N,) int32, the rigid body of each particle
    (-1 for none), in the order of ``scene.bodies`` and then the bridge's
    superstructure; densities: kg/m^3 of each body (the superstructure's from
    its mass per length and its particle count); tank: (d,) m, the inner sizes
    as built, each ``scene.tank[k]`` rounded to a whole number of l0 (the
    walls' faces lie on the lattice's cell faces; ``tank_notes``)."""

    x: np.ndarray
    tag: np.ndarray
    domain_lo: np.ndarray
    domain_hi: np.ndarray
    fluid_height: float
    body: np.ndarray
    densities: tuple[float, ...] = ()  # kg/m^3 of each body
    tank: tuple[float, ...] = ()  # m, the inner sizes as built

    @property
    def counts(self) -> dict[str, int]:
        return {
            t.name.lower(): int(np.sum(self.tag == t))
            for t in Tag
            if np.any(self.tag == t)
        }


def uniaxial_stiffness(dim: int, re_cells: float) -> float:
    """kappa = d(n/n0)/d(strain) for a lattice squeezed along the vertical axis:
    kappa = -(1/n0) sum_j w'(r) r_z^2 / r, with w of eq. (5), in lattice units."""
    offsets = kernels.lattice_offsets(dim, re_cells)
    r = np.sqrt(np.sum(offsets**2, axis=1))
    n0 = sum(kernels.weight(r, re_cells).tolist(), 0.0)
    s = sum((kernels.weight_slope(r, re_cells) * offsets[:, -1] ** 2 / r).tolist(), 0.0)
    return -s / n0


def hydrostatic_start(sp: SceneParticles, cfg: Config, c: float) -> SceneParticles:
    """Squeeze each fluid block vertically so that its number density already
    carries the hydrostatic pressure: P = c^2 rho0 (n/n0 - 1) = rho0 g (top - z),
    i.e. a local vertical strain g (top - z) / (c^2 kappa). The block's floor
    stays put and its top sinks by the integral of that strain (a fraction
    g H / (2 c^2 kappa) of its height, about 1e-3 at Ma = 0.2)."""
    g = cfg.physics.g
    kappa = uniaxial_stiffness(cfg.scene.dim, cfg.numerics.re_density)
    x = sp.x.copy()
    fluid = sp.tag == Tag.FLUID
    for b in cfg.scene.fluid:
        inside = fluid & np.all(
            (x > np.asarray(b.min)) & (x < np.asarray(b.max)), axis=1
        )
        z0, top = b.min[-1], b.max[-1]
        z = sp.x[inside, -1]
        squeeze = g / (c * c * kappa)
        x[inside, -1] = z - squeeze * (top * (z - z0) - 0.5 * (z * z - z0 * z0))
    return dataclasses.replace(sp, x=x)


def fluid_height(cfg: Config) -> float:
    """The tallest fluid column above the floor, m (H of u_max, eq. 10)."""
    return float(max(b.max[-1] for b in cfg.scene.fluid))


def _inside(centres: np.ndarray, b) -> np.ndarray:
    """Which lattice centres (..., d) lie strictly inside the box b."""
    return np.all(
        (centres > np.asarray(b.min)) & (centres < np.asarray(b.max)), axis=-1
    )


def _cells(size: float, l0: float, where: str) -> int:
    n = round(size / l0)
    if n < 1:
        raise ConfigError(
            f"{where} = {size} m is below one particle spacing l0 = {l0} m"
        )
    return n


def built_length(size: float, l0: float, where: str = "size") -> float:
    """The length, m, that ``build`` makes of a tank side of ``size`` m: a
    whole number of l0 (1.61 m at l0 = 7.5 mm is 1.6125 m), so that points
    meant for a wall can go on its face as built."""
    return _cells(size, l0, where) * l0


def build(cfg: Config, extra_bodies=(), extra_masses=()) -> SceneParticles:
    """All particles of ``cfg.scene`` at spacing ``cfg.numerics.l0``.

    extra_bodies: more rigid bodies after ``scene.bodies``, each a list of
    boxes (their union), with their masses ``extra_masses`` (kg, per metre
    in 2D), from which their densities follow: a scene generator's bodies
    (the bridge deck of ``bridge.superstructure``; ``build.build`` expands
    the bridge's water and piers into ``cfg`` before)."""
    shapes = [[b] for b in cfg.scene.bodies]  # each body a union of boxes
    shapes += [list(boxes) for boxes in extra_bodies]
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
        solid |= _inside(centres, b)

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
        fluid |= _inside(centres, b)
    fluid &= ~solid
    body = np.full(shape, -1, np.int32)
    for k, boxes in enumerate(shapes):
        for b in boxes:
            body[_inside(centres, b) & ~solid & (body < 0)] = k
    for k in range(len(shapes)):
        if not (body == k).any():
            what = f"scene.bodies[{k}]" if k < len(s.bodies) else "the bridge deck"
            # (the only generator of extra bodies is the bridge)
            raise ConfigError(
                f"{what} holds no particle at this l0: enlarge it or lower l0"
            )
    densities = [b.density for b in s.bodies]
    for k, mass in enumerate(extra_masses):
        count = int((body == len(s.bodies) + k).sum())
        densities.append(mass / (count * l0**dim))
    fluid &= body < 0
    if not fluid.any():
        raise ConfigError(
            "scene.fluid holds no particle at this l0: enlarge the blocks or lower l0"
        )

    rigid = body >= 0
    water = centres[fluid]
    if s.jitter > 0:  # one member of an ensemble of this scene
        rng = np.random.default_rng(s.seed)
        water = water + rng.uniform(-s.jitter, s.jitter, water.shape) * l0
    x = np.concatenate([water, centres[rigid], centres[wall], centres[dummy]])
    ids = np.concatenate(
        [np.full(fluid.sum(), -1), body[rigid], np.full(wall.sum() + dummy.sum(), -1)]
    ).astype(np.int32)
    tag = np.concatenate(
        [
            np.full(fluid.sum(), Tag.FLUID, np.int8),
            np.full(rigid.sum(), Tag.RIGID, np.int8),
            np.full(wall.sum(), Tag.WALL, np.int8),
            np.full(dummy.sum(), Tag.DUMMY, np.int8),
        ]
    )
    domain_lo = np.array([low * l0 for low in lo], float)
    domain_hi = np.array([h * l0 for h in hi], float)
    headroom = s.headroom if s.headroom > 0 else s.tank[-1]
    domain_hi[-1] = max(domain_hi[-1], inner[-1] * l0 + headroom)
    height = fluid_height(cfg)
    return SceneParticles(
        x,
        tag,
        domain_lo,
        domain_hi,
        float(height),
        ids,
        tuple(densities),
        tuple(n * l0 for n in inner),
    )


# float32's spacing near the bodies, in l0, from which a run is told
# (``precision_notes``): the bridge section's l0 = 8-3 mm span 1.5e-5 to
# 4e-5 l0 at the deck, and float32 read a box deck's horizontal force
# beyond chance at 4e-5 only; below a quarter of that a run is not told
COARSE_POSITIONS = 1e-5


def precision_notes(cfg: Config, sp: SceneParticles) -> list[str]:
    """One line for a float32 run with rigid bodies that keeps its positions
    in float32, where a float32 coordinate near the bodies is coarser than
    ``COARSE_POSITIONS`` l0: how coarse. That rounding is fixed in metres, so
    it grows against l0 as l0 falls; on a box deck in the bridge section's
    bore at l0 = 3 mm (4e-5 l0 at the deck) float32 read the filtered
    horizontal force 26-34 % above float64, and float32 with
    ``numerics.positions = "float64"`` did not (docs/loads.md, what float32
    changes)."""
    nu = cfg.numerics
    bodies = sp.tag == Tag.RIGID
    if nu.dtype != "float32" or nu.positions or not bodies.any():
        return []
    far = float(np.abs(sp.x[bodies]).max())
    ulp = float(np.spacing(np.float32(far)))
    if ulp < COARSE_POSITIONS * nu.l0:
        return []
    return [
        f"float32 positions: near the bodies (coordinates up to {far:.3g} m) a "
        f"position is a multiple of {ulp:.2g} m = {ulp / nu.l0:.1g} l0, a "
        "rounding that grows against l0 as l0 falls (at 4e-5 l0, l0 = 3 mm, "
        "float32 read a held box deck's filtered horizontal force 26-34 % "
        "above float64; docs/loads.md). For body loads that compare across l0 or "
        'with float64, set numerics.positions = "float64" (1.10x the float32 '
        "step on a 2-core CPU)"
    ]


def tank_notes(cfg: Config, sp: SceneParticles) -> list[str]:
    """One line for each side of ``scene.tank`` that the lattice moved: the
    tank is built a whole number of l0 long on each axis, so a side of
    1.61 m at l0 = 7.5 mm becomes 215 l0 = 1.6125 m, and a probe or body
    placed against the nominal far wall sits 2.5 mm off its face as built."""
    l0 = cfg.numerics.l0
    notes = []
    for k, (asked, built) in enumerate(zip(cfg.scene.tank, sp.tank, strict=True)):
        if abs(built - asked) > 1e-6 * l0:
            notes.append(
                f"scene.tank[{k}] = {asked:g} m is built {built:.6g} m "
                f"({round(built / l0)} l0, {built - asked:+.3g} m): the walls lie "
                f"on whole l0; choose a multiple of numerics.l0 = {l0:g} m, or "
                "place wall-referenced points at the built face"
            )
    return notes
