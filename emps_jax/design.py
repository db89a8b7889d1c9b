"""Differentiable design studies: bearing loads as functions of girder geometry.

The whole rollout of a held bridge deck is one JAX function of a pytree of
geometry parameters (``Design``), so that ``jax.grad`` and ``jax.jvp`` give
the sensitivity of the peak uplift on the bearings to the girder's shape.

Design family. The particles of one lattice design (``scene.build`` of the
configuration) are kept, with their count and masses, and moved smoothly
with the parameters (``DesignFamily.positions``; affine in each, except that
the slope's lever arms move with the overhang and the fairing's run scales
with the depth):

* the whole deck moves vertically with the soffit clearance;
* the web particles of each girder are stretched vertically between the top
  of the bottom flange and the slab's underside with the girder depth (the
  flange keeps its thickness, the slab rides on the webs);
* each girder's web and flange move horizontally with the overhang (the
  outer girders ``overhang`` in from the deck edges, the rest evenly between,
  as in ``bridge.girder_centres``; at the fixed deck width this is also the
  girder spacing);
* the fairing's particles (``bridge.fairing``: one per layer from the
  soffit to the slab's offshore edge) stretch with the girder depth and
  slide horizontally along their layer with the fairing's run, so that they
  stay on the plate from the edge to its foot;
* with a cross-slope the slab's particles rise or fall linearly with their
  distance from the deck's centre line, and each girder (kept vertical)
  with the slab above its web, so that the road level stays at the centre
  line (a shear of the section, not a rotation: the slab's particle spacing
  grows by sqrt(1 + s^2), 2e-4 at 2 %).

Designs outside the family (a web squeezed or stretched past what its
particles can span, girders that touch, a deck past the bed, a slope beyond
a road's) are refused by ``DesignFamily.check`` on the host, naming the
parameter, its value and its bounds; optimisation loops project onto
``DesignFamily.bounds`` (``project``), which keeps every iterate inside the
parameter box (the particle rules of ``check`` can still refuse one near
their edges).

At the lattice design's own parameters the particles are exactly those of
``scene.build``. The superstructure's mass is held by construction (each
particle keeps its mass: the same weight and, for a stretch, the same steel),
while its centre of mass, inertia and body-frame offsets are recomputed in
JAX from the moved particles (``rigid.mass_properties``, as ``build.build``
computes them for every body).

Rollout. ``rollout(design, params0, state0, nbr0, setup)`` applies the
design (``DesignFamily.apply``: the deck's particles and body in the state,
its mass properties and offsets in ``Params``; the bearings reset with an
infinite capacity, so the deck is held throughout), then advances
``setup.n_steps`` steps by the rollout engine (``rollout.make_chunk``) in
frames of ``setup.chunk_steps``: the neighbour list is rebuilt at the start of each
chunk from ``lax.stop_gradient`` positions (indices are never differentiated;
the step's own Verlet updates see detached positions too), and each chunk is
wrapped in ``jax.checkpoint`` so that reverse mode stores one state per chunk
and recomputes the chunk's steps on the way back; with ``setup.remat =
"step"`` (the default) every step inside a chunk is checkpointed too, so that
only one step's residuals are ever held (one more forward pass; about 10x
less memory than ``"chunk"``, and faster on CPU). The result is the per-step force F on the deck (fluid push plus self
weight, N per metre in 2D, ``state.force``) from which ``objectives`` forms
the smooth peak uplift (log-mean-exp over the steps at a temperature), the
hard peak, the failure margin peak F_v - F_d and the peak horizontal force.

The held deck's bookkeeping that has no physical gradient is detached in the
loop (``state.bearings``: peaks and flags; the body's velocity, orientation
and angular velocity, identically zero while held), so that no 0 * inf of a
guarded square root at zero (|F_h|, |omega|) reaches a gradient; the deck's
particles are placed each step from its centre of mass and offsets, which
carry the design's gradient.

Ensembles. ``prepare_ensemble`` pre-runs B starts (reservoir heights and
jitter seeds of the fluid's start) as one ``batch.WaveBatch``; its
``Setup`` is ``batched``: one design applied to every member, the members
stepped as one ``vmap``ped batch, and the objective the ensemble mean of the
members' objectives (each member's in ``aux``). Averaging smooths the
objective as 1/sqrt(B); the pathwise derivative, exact for the rollout,
follows the slope of the averaged objective only over the first few hundred
steps of an impact (docs/design.md).

Typical use::

    case = prepare(cfg, t_start)            # host: pre-run to just before impact
    setup = Setup.of(case, n_steps=500, chunk_steps=25)
    value, grad = jax.jit(jax.value_and_grad(
        lambda d: objective(d, *case.start, setup)[0]))(case.default)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax

from . import bearings, bridge, fluid, rigid
from .config import Config
from .neighbours import NeighborList, Neighbours
from .params import Params, Static
from .state import State, Tag

SLAB, WEB, FLANGE, FAIRING = 0, 1, 2, 3
# the web's particle spacing a design may scale by (``DesignFamily.check``):
# squeezed below half they pile up, stretched past 1.5 l0 fluid squeezes
# between them
WEB_STRETCH = (0.5, 1.5)
MAX_CROSS_SLOPE = 0.1  # rise per run: past a road's superelevation (8-10 %)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Design:
    """Geometry parameters of a girder section (each a () array or float).

    girder_depth: soffit to the slab's underside (web plus bottom flange), m.
    clearance: soffit above still water, m (at the deck's centre line when
    the deck is sloped).
    overhang: deck edge to the outer girders' web centres, m. The deck width
    is fixed, so this lever also sets the girder spacing,
    (width - 2 overhang) / (girders - 1) (``DesignFamily.spacing``).
    cross_slope: the deck's cross-fall, rise per run (0.02 = 2 %), positive
    when the offshore (upstream, -x) edge is the higher; the road level is
    held at the centre line, the girders stay vertical under the slab.
    fairing_run: the fairing plate's horizontal run per unit drop from the
    slab's offshore edge (``bridge.fairing``; 0: a vertical fascia); its
    foot is girder_depth * fairing_run in from the edge.
    """

    girder_depth: Array
    clearance: Array
    overhang: Array
    cross_slope: Array = 0.0
    fairing_run: Array = 0.0

    def astype(self, dtype) -> Design:
        return jax.tree.map(lambda a: jnp.asarray(a, dtype), self)

    def as_dict(self) -> dict[str, float]:
        return {k: float(getattr(self, k)) for k in FIELDS}

    def replace(self, **kw) -> Design:
        return dataclasses.replace(self, **kw)


FIELDS = tuple(f.name for f in dataclasses.fields(Design))


def unit(name: str, dtype=jnp.float64) -> Design:
    """The design direction of one parameter (1 m in ``name``, 0 elsewhere)."""
    return Design(**{k: jnp.asarray(float(k == name), dtype) for k in FIELDS})


@dataclasses.dataclass(frozen=True, eq=False)
class DesignFamily:
    """The lattice design that a ``Design`` moves (static: NumPy arrays).

    body: the deck's body index.  rows: (M,) entries of the body particles
    (``Static.body_rows``, ``Params.bodies``) that belong to the deck.
    particle_rows: (M,) their particle rows.  x0: (M, d) their positions in the lattice design, m.
    part: (M,) SLAB, WEB or FLANGE.  girder: (M,) girder of each (-1: slab).
    z_soffit, z_flange, z_slab: heights of the soffit, the flange top and the
    slab's underside in the lattice design, m.  default: the lattice design's
    parameters.  n_girders: girder count.  mass: (M,) particle masses, kg.
    still_water: m.  l0: m.  dim: 2 or 3.  g: m/s^2.  x_centre: the deck's
    centre line, m.  anchor: (M,) x of the vertical each particle hangs on in
    the lattice design (its own x on the slab, its girder's web centre
    below; the slab's edge for the fairing), m.  width: deck width, m.
    flange_width: bottom-flange width, m.  has_fairing: the lattice design
    has a fairing (``bridge.fairing``).
    """

    body: int
    rows: np.ndarray
    particle_rows: np.ndarray
    x0: np.ndarray
    part: np.ndarray
    girder: np.ndarray
    z_soffit: float
    z_flange: float
    z_slab: float
    default: Design
    n_girders: int
    mass: np.ndarray
    still_water: float
    l0: float
    dim: int
    g: float
    x_centre: float
    anchor: np.ndarray
    width: float
    flange_width: float
    has_fairing: bool = False

    @classmethod
    def of(
        cls, cfg: Config, static: Static, params: Params, state: State
    ) -> DesignFamily:
        """The family of ``cfg``'s bridge deck (the last body, built by
        ``build.build``; positions read from ``state``, which must still
        hold the deck where the lattice design put it)."""
        b, l0, dim = cfg.bridge, cfg.numerics.l0, cfg.scene.dim
        if not b.enabled:
            raise ValueError("design studies need a [bridge] with enabled = true")
        body = static.n_bodies - 1
        rows = np.nonzero(static.body_of == body)[0]
        particle_rows = static.body_rows[rows]
        x0 = np.asarray(state.particles.x, float)[particle_rows]
        z_s = bridge.soffit(b, l0)
        z_fl = z_s + b.flange_layers * l0
        z_sl = z_s + bridge.face(b.girder_depth, l0)
        z = x0[:, -1]
        part = np.where(z > z_sl, SLAB, np.where(z < z_fl, FLANGE, WEB))
        boxes = bridge.superstructure(cfg)[1 : 1 + 2 * b.girders]  # web, flange
        girder = np.full(len(x0), -1)
        for k in range(len(boxes) // 2):  # a web layer is as wide as the web only
            for box, layer in ((boxes[2 * k], WEB), (boxes[2 * k + 1], FLANGE)):
                inside = (x0[:, 0] > box.min[0]) & (x0[:, 0] < box.max[0])
                girder[inside & (part == layer)] = k
        for lo_, hi_ in bridge.fairing_cells(cfg):
            xz = x0[:, [0, -1]]  # the section's plane (3D: every y)
            inside = np.all((xz > np.asarray(lo_)) & (xz < np.asarray(hi_)), axis=1)
            part[inside & (girder < 0) & (part != SLAB)] = FAIRING
        if np.any((part != SLAB) & (part != FAIRING) & (girder < 0)):
            raise ValueError("a girder particle lies outside every girder box")
        slab_x = x0[part == SLAB, 0]
        lo, hi = slab_x.min() - 0.5 * l0, slab_x.max() + 0.5 * l0
        anchor = x0[:, 0].copy()
        for k in range(len(boxes) // 2):
            anchor[girder == k] = x0[(girder == k) & (part == WEB), 0].mean()
        anchor[part == FAIRING] = lo + 0.5 * l0  # it hangs from the slab's edge
        flange_x = x0[(girder == 0) & (part == FLANGE), 0]
        default = Design(
            girder_depth=z_sl - z_s,
            clearance=z_s - b.still_water,
            overhang=float(b.overhang),
            fairing_run=float(b.fairing_run) if b.fairing else 0.0,
        )
        return cls(
            body=body,
            rows=rows,
            particle_rows=particle_rows,
            x0=x0,
            part=part,
            girder=girder,
            z_soffit=z_s,
            z_flange=z_fl,
            z_slab=z_sl,
            default=default,
            n_girders=b.girders,
            mass=np.asarray(params.bodies.particle_mass, float)[rows],
            still_water=b.still_water,
            l0=l0,
            dim=dim,
            g=cfg.physics.g,
            x_centre=0.5 * (lo + hi),
            anchor=anchor,
            width=hi - lo,
            flange_width=float(np.ptp(flange_x)) + l0,
            has_fairing=bool(np.any(part == FAIRING)),
        )

    @property
    def flange(self) -> float:
        """Bottom-flange thickness, m (fixed in the family)."""
        return self.z_flange - self.z_soffit

    @property
    def weight(self) -> float:
        """M g of the deck, N (per metre in 2D); fixed in the family."""
        return float(self.mass.sum()) * self.g

    def positions(self, design: Design) -> Array:
        """(M, d) deck particle positions of ``design``, m: smooth in the
        parameters (module doc), equal to ``x0`` at ``default``."""
        d0 = self.default
        x0 = jnp.asarray(self.x0, jnp.result_type(design.girder_depth, float))
        z = x0[:, -1]
        shift = design.clearance - d0.clearance
        stretch = (design.girder_depth - self.flange) / (d0.girder_depth - self.flange)
        z_web = self.z_flange + shift + (z - self.z_flange) * stretch
        part = jnp.asarray(self.part)
        depth_ratio = design.girder_depth / d0.girder_depth
        z_fairing = self.z_soffit + shift + (z - self.z_soffit) * depth_ratio
        z_new = jnp.select(
            [part == FLANGE, part == WEB, part == FAIRING],
            [z + shift, z_web, z_fairing],
            z + shift + design.girder_depth - d0.girder_depth,  # the slab
        )
        # the fairing's particles stay on the plate: their run below the slab
        below0 = self.z_slab - z
        slide = below0 * (depth_ratio * design.fairing_run - d0.fairing_run)
        g = jnp.asarray(self.girder)
        if self.n_girders > 1:
            lever = 1.0 - 2.0 * g / (self.n_girders - 1)  # +1 upstream, -1 downstream
        else:
            lever = jnp.zeros_like(g, x0.dtype)
        dx = jnp.where(g >= 0, lever * (design.overhang - d0.overhang), 0.0)
        anchor = jnp.asarray(self.anchor, x0.dtype) + dx
        dx = dx + jnp.where(part == FAIRING, slide, 0.0)
        z_new = z_new + design.cross_slope * (self.x_centre - anchor)
        out = x0.at[:, -1].set(z_new)
        return out.at[:, 0].add(dx)

    def spacing(self, design: Design) -> float:
        """The smallest centre-to-centre distance between neighbouring
        girders' webs in ``design``, m (host side; 0 for one girder). The
        lattice snaps each web to a particle column, so the spacings of one
        design can differ by an l0 from (width - 2 overhang) / (girders - 1)
        and from each other."""
        return self._spacing(self._moved(design))

    def _moved(self, design: Design) -> np.ndarray:
        """(M, d) positions of ``design`` on the host, float64."""
        return np.asarray(self.positions(design.astype(jnp.float64)))

    def _spacing(self, x: np.ndarray) -> float:
        """``spacing`` of the deck particles at x (M, d)."""
        if self.n_girders < 2:
            return 0.0
        centres = [
            x[(self.girder == k) & (self.part == WEB), 0].mean()
            for k in range(self.n_girders)
        ]
        return float(np.min(np.diff(np.sort(centres))))

    def bounds(self) -> dict[str, tuple[float, float]]:
        """(low, high) of each parameter that ``check`` accepts (the others
        limits of ``check`` come from combinations: see there)."""
        d0, l0, fl = self.default, self.l0, self.flange
        web0 = float(d0.girder_depth) - fl
        lowest = max(fl + WEB_STRETCH[0] * web0, fl + l0)
        spacing_min = self.flange_width + l0
        out = {
            "girder_depth": (lowest, fl + WEB_STRETCH[1] * web0),
            "clearance": (2.0 * l0 - self.still_water, math.inf),
            "overhang": (0.5 * self.flange_width, 0.5 * self.width),
            "cross_slope": (-MAX_CROSS_SLOPE, MAX_CROSS_SLOPE),
            # a coarse box; check() also bounds the plate's particle gaps
            "fairing_run": (0.0, 1.0) if self.has_fairing else (0.0, 0.0),
        }
        if self.n_girders > 1:
            hi = 0.5 * (self.width - (self.n_girders - 1) * spacing_min)
            out["overhang"] = (out["overhang"][0], hi)
        return out

    def check(self, design: Design) -> Design:
        """``design`` if the family can build it (host side, concrete
        values), else a ``ValueError`` that names the parameter, its value
        and the bounds (``bounds``): the web's particles stretched or
        squeezed by more than ``WEB_STRETCH`` (rebuild the lattice design at
        the new depth instead), the soffit less than 2 l0 above the bed
        (nominally, and at the girder that a cross-slope lowers most),
        girders closer than a flange width plus l0 or a flange past the deck
        edge, a cross-slope steeper than ``MAX_CROSS_SLOPE``, a fairing run
        outside [0, 1] or one on a lattice design without a fairing; and, on
        the moved particles: girders whose webs are closer than a flange
        width plus l0 (``spacing``), a fairing with neighbouring particles
        more than ``WEB_STRETCH[1]`` l0 apart or one within ``WEB_STRETCH[0]``
        l0 of a girder's particle."""
        why = {
            "girder_depth": "a web stretched or squeezed past what its particles "
            "span (rebuild the lattice at the new bridge.girder_depth)",
            "clearance": "the soffit within 2 l0 of the bed",
            "overhang": "a flange past the deck edge or girders closer than a "
            "flange width plus l0",
            "cross_slope": "steeper than a road's superelevation",
            "fairing_run": "a fairing leaning offshore (< 0) or flatter than 45 "
            "degrees (> 1)"
            if self.has_fairing
            else "the lattice design has no fairing (set bridge.fairing = true)",
        }
        for key, (lo, hi) in self.bounds().items():
            v = float(getattr(design, key))
            if not lo - 1e-12 <= v <= hi + 1e-12:
                raise ValueError(
                    f"design {key} = {v:.6g} is outside the family's "
                    f"[{lo:.6g}, {hi:.6g}]: {why[key]}; move it inside"
                )
        l0 = self.l0
        x = self._moved(design)
        if float(design.cross_slope) != 0.0:
            # the slope lowers the girders on one side below the nominal soffit
            flat = self._moved(design.replace(cross_slope=0.0))
            drop = float(flat[:, -1].min() - x[:, -1].min())
            soffit = self.still_water + float(design.clearance) - drop
            if soffit < 2.0 * l0 - 1e-12:
                raise ValueError(
                    f"design cross_slope = {float(design.cross_slope):.6g} with "
                    f"clearance = {float(design.clearance):.6g} puts the lowest "
                    f"girder's soffit {soffit:.4g} m above the bed, within 2 l0 = "
                    f"{2.0 * l0:.4g} m: raise the clearance or flatten the slope"
                )
        spacing = self._spacing(x)
        if self.n_girders > 1 and spacing < self.flange_width + l0 - 1e-12:
            raise ValueError(
                f"design overhang = {float(design.overhang):.6g} brings two girders' "
                f"webs {spacing:.4g} m apart, closer than a flange width "
                f"plus l0 = {self.flange_width + l0:.4g} m: lower the overhang"
            )
        if self.has_fairing:
            plate = x[self.part == FAIRING]
            plate = plate[np.argsort(plate[:, -1])]
            gap = float(np.max(np.linalg.norm(np.diff(plate, axis=0), axis=1))) / l0
            girders = x[self.girder >= 0]
            near = np.min(
                np.linalg.norm(plate[:, None, :] - girders[None, :, :], axis=-1)
            )
            run = float(design.fairing_run)
            if gap > WEB_STRETCH[1] + 1e-9:
                raise ValueError(
                    f"design fairing_run = {run:.6g} spreads the fairing's particles "
                    f"{gap:.3g} l0 apart (at most {WEB_STRETCH[1]}): move it towards "
                    f"the lattice's {float(self.default.fairing_run):.6g} or rebuild "
                    "the lattice at the new bridge.fairing_run"
                )
            if near < WEB_STRETCH[0] * l0 - 1e-12:
                raise ValueError(
                    f"design fairing_run = {run:.6g} puts a fairing particle "
                    f"{near / l0:.3g} l0 from a girder's (at least {WEB_STRETCH[0]}): "
                    "lower fairing_run or girder_depth, or widen the overhang"
                )
        return design

    def project(self, design: Design) -> Design:
        """``design`` clipped into ``bounds`` and the fairing's foot to the
        first flange, nominally (for optimisation loops). The particle rules
        of ``check`` (girder spacing at the lattice, the fairing's gaps and
        clearance) can still refuse a projected design near their edges."""
        b = self.bounds()
        d = design.replace(
            **{k: jnp.clip(getattr(design, k), lo, hi) for k, (lo, hi) in b.items()}
        )
        room = bridge.fairing_room(d.overhang, self.flange_width)
        return d.replace(fairing_run=jnp.minimum(d.fairing_run, room / d.girder_depth))

    def mass_properties(self, design: Design):
        """(total kg, com (3,) m, inertia (3, 3) kg m^2) of ``design``."""
        x = self.positions(design)
        return rigid.mass_properties(
            x, jnp.asarray(self.mass, x.dtype), self.l0, self.dim
        )

    def apply(
        self, design: Design, params: Params, state: State
    ) -> tuple[Params, State]:
        """(params, state) with the deck moved to ``design``: its particles
        (at rest), centre of mass, inertia and offsets recomputed, the body
        at rest and unrotated, and its bearings reset: held with infinite
        uplift and shear capacity, the load filter at the dead load, the
        peaks cleared."""
        k, dim = self.body, self.dim
        xd = self.positions(design)
        total, com, inertia = self.mass_properties(design)
        pt, b, br = state.particles, state.bodies, state.bearings
        rows = jnp.asarray(self.particle_rows)
        x = pt.x.at[rows].set(xd.astype(pt.x.dtype))
        v = pt.v.at[rows].set(0.0)
        f = b.x.dtype
        bodies = rigid.Bodies(
            x=b.x.at[k].set(com.astype(f)),
            q=b.q.at[k].set(jnp.asarray([1.0, 0.0, 0.0, 0.0], f)),
            v=b.v.at[k].set(0.0),
            omega=b.omega.at[k].set(0.0),
        )
        bp = params.bodies
        body_prm = dataclasses.replace(
            bp,
            mass=bp.mass.at[k].set(total.astype(f)),
            inertia=bp.inertia.at[k].set(inertia.astype(f)),
            offset=bp.offset.at[self.rows, :dim].set(
                (xd - com[:dim]).astype(bp.offset.dtype)
            ),
        )
        bearing_prm = dataclasses.replace(
            params.bearings,
            capacity=params.bearings.capacity.at[k].set(jnp.inf),
            shear_capacity=params.bearings.shear_capacity.at[k].set(jnp.inf),
        )
        dead = jnp.zeros(3, br.load.dtype).at[dim - 1].set(-total * self.g)
        held = dataclasses.replace(
            br,
            held=br.held.at[k].set(True),
            failed_step=br.failed_step.at[k].set(-1),
            peak_uplift=br.peak_uplift.at[k].set(-jnp.inf),
            peak_horizontal=br.peak_horizontal.at[k].set(0.0),
            load=br.load.at[k].set(dead),
        )
        params = params.replace(bodies=body_prm, bearings=bearing_prm)
        state = state.replace(
            particles=pt.replace(x=x, v=v), bodies=bodies, bearings=held
        )
        return params, state

    def fluid_gap(self, design: Design, state: State) -> float:
        """Smallest distance from the moved deck to a fluid particle of
        ``state``, in l0 (host side): above about 1 nothing overlaps."""
        xd = np.asarray(self.positions(design.astype(jnp.float64)))
        pt = state.particles
        xf = np.asarray(pt.x, float)[np.asarray(pt.tag) == Tag.FLUID]
        near = xf[np.all(np.abs(xf - xd.mean(0)) < np.ptp(xd, 0) + 0.1, axis=1)]
        if len(near) == 0:
            return math.inf
        d2 = ((near[:, None, :] - xd[None, :, :]) ** 2).sum(-1)
        return float(np.sqrt(d2.min()) / self.l0)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Trace:
    """What a rollout returns (T = n_steps).

    force: (T, 3) F on the deck in each step, N (per metre in 2D): the fluid's
    push plus the self weight, i.e. minus the bearing reaction.
    error: () int32 ``Error`` flags of the run.  overflow: () bool, the
    neighbour list ran out of room (the run must be repeated with more).
    weight: () M g of the deck, N.  start_load: (3,) the load filter's start.
    dt: () the time step, s.
    """

    force: Array
    error: Array
    overflow: Array
    weight: Array
    start_load: Array
    dt: Array


@dataclasses.dataclass(frozen=True, eq=False)
class Setup:
    """Static description of a differentiable rollout.

    family: the design family.  static: the run's ``Static``.  neighbours:
    the neighbour search of the scene.  n_steps: steps of the rollout, a
    multiple of ``chunk_steps``, the steps between neighbour-list rebuilds
    and checkpoints.  remat: "step" (checkpoint each chunk and each step
    within it: reverse mode stores one state per chunk and per step of one
    chunk, and one step's residuals; the default), "chunk" (each chunk
    only: it stores all residuals of one chunk, about 20 MB per step at 2400
    particles) or "none". batched: the start (params0, state0, nbr0) is an
    ensemble, stacked on a leading member axis (``prepare_ensemble``): the
    members step as one ``vmap``ped batch, their list rebuilt for all
    together when any member's particles moved 0.6 skin/2 (as
    ``batch.WaveBatch`` does; under ``vmap`` the step's own conditional
    rebuild would run in every step). truncate: 0 for the exact gradient;
    K > 0 cuts the fluid's tangent every K steps (``lax.stop_gradient`` on
    the fluid particles' fields: truncated backpropagation), so that the
    derivative is the response of the force to the design through at most
    K steps of the flow's memory: biased, but free of the exponential
    growth of the chaotic flow's tangent (docs/design.md). The values are
    unchanged. adjoint: "autodiff" (JAX's transposes) or "gather" (the pair
    sums' hand-written adjoints, ``adjoints.py``: the same gradient to
    round-off without the backward's scatter-adds; reverse mode only, so
    ``directional`` needs "autodiff"; the paper scheme without the collision
    guard).
    """

    family: DesignFamily
    static: Static
    neighbours: Neighbours
    n_steps: int
    chunk_steps: int
    remat: str = "step"
    batched: bool = False
    truncate: int = 0
    adjoint: str = "autodiff"

    def __post_init__(self):
        if self.adjoint not in ("autodiff", "gather"):
            raise ValueError(
                f"adjoint must be 'autodiff' or 'gather', got {self.adjoint!r}"
            )
        if self.adjoint == "gather":
            from . import adjoints

            adjoints.check(self.static)
        if self.truncate < 0:
            raise ValueError(f"truncate must be >= 0 steps, got {self.truncate}")
        if self.n_steps % self.chunk_steps:
            raise ValueError(
                f"n_steps = {self.n_steps} is not a multiple of chunk_steps = {self.chunk_steps}"
            )
        if self.remat not in REMATS:
            raise ValueError(
                f"remat must be one of {tuple(REMATS)}, got {self.remat!r}"
            )

    @classmethod
    def of(
        cls,
        case: Case,
        n_steps: int,
        chunk_steps: int,
        remat: str = "step",
        truncate: int = 0,
        adjoint: str = "autodiff",
    ):
        return cls(
            case.family,
            case.static,
            case.neighbours,
            n_steps,
            chunk_steps,
            remat,
            batched=case.members > 0,
            truncate=truncate,
            adjoint=adjoint,
        )

    @property
    def n_chunks(self) -> int:
        return self.n_steps // self.chunk_steps


# the design study's names for the engine's rematerialisation policies
REMATS = {"none": "none", "chunk": "frame", "step": "step"}


def _detach_bookkeeping(params: Params, state: State) -> State:
    """A held deck's bookkeeping has no physical gradient: detach it (module
    doc), so that no 0 * inf of a guarded square root at zero reaches one."""
    b = state.bodies
    bodies = rigid.Bodies(
        x=b.x,
        q=lax.stop_gradient(b.q),
        v=lax.stop_gradient(b.v),
        omega=lax.stop_gradient(b.omega),
    )
    return state.replace(
        bodies=bodies,
        bearings=lax.stop_gradient(state.bearings),
        torque=lax.stop_gradient(state.torque),
    )


def _after_step(truncate: int) -> Callable:
    """The design rollout's after_step: the held deck's bookkeeping detached,
    and with ``truncate`` the fluid's tangent cut every ``truncate`` steps."""
    if not truncate:
        return _detach_bookkeeping
    cut = _cut_fluid_tangent(truncate)
    return lambda params, state: cut(params, _detach_bookkeeping(params, state))


def _cut_fluid_tangent(every: int) -> Callable:
    """after_step(params, state): the fluid particles' fields detached in
    the steps that are multiples of ``every`` (values unchanged); works on
    one state or a stack of members."""

    def cut(params: Params, state: State) -> State:
        pt = state.particles
        now = jnp.expand_dims(state.step % every == 0, -1)
        rows = (pt.tag == Tag.FLUID) & now

        def detach(a):
            if a is None:
                return None
            mask = rows.reshape(rows.shape + (1,) * (a.ndim - rows.ndim))
            return jnp.where(mask, lax.stop_gradient(a), a)

        return state.replace(
            particles=pt.replace(
                x=detach(pt.x),
                v=detach(pt.v),
                p=detach(pt.p),
                n=detach(pt.n),
                diffused=detach(pt.diffused),
            )
        )

    return cut


def rollout(
    design: Design, params0: Params, state0: State, nbr0: NeighborList, setup: Setup
) -> Trace:
    """Apply ``design`` to (params0, state0) and advance ``setup.n_steps``
    steps with the deck held, by the engine (``rollout.make_chunk``: the
    list rebuilt from detached positions at each chunk's start, chunks and
    steps checkpointed as ``setup.remat`` says). nbr0: a neighbour list
    allocated for ``state0`` (its capacity is kept). Differentiable in
    ``design`` and in ``params0``. With ``setup.batched`` every argument
    but the design has a leading member axis B, and so has every field of
    the ``Trace`` (force (B, T, 3))."""
    from .rollout import make_chunk

    fam, k, batched = setup.family, setup.family.body, setup.batched
    static = setup.static
    if setup.adjoint == "gather":
        static = dataclasses.replace(static, pair_adjoint=True)
    chunk = make_chunk(
        fluid.make_step(
            static, setup.neighbours, update_list=not batched, detach_list=True
        ),
        setup.neighbours,
        setup.n_chunks,
        setup.chunk_steps,
        record_step=lambda s: s.force[..., k, :],
        after_step=_after_step(setup.truncate),
        rebuild="moved" if batched else "frame",
        remat=REMATS[setup.remat],
        batched=batched,
        detach_list=True,
    )
    apply = jax.vmap(fam.apply, in_axes=(None, 0, 0)) if batched else fam.apply
    params, state = apply(design, params0, state0)
    start = state.bearings.load[..., k, :]
    state, nbr, out = chunk(params, state, nbr0)
    force = out["steps"].reshape(setup.n_steps, *start.shape)
    return Trace(
        force=jnp.moveaxis(force, 0, -2),
        error=state.error,
        overflow=nbr.did_buffer_overflow != 0,
        weight=params.bodies.mass[..., k] * fam.g,
        start_load=start,
        dt=params.dt,
    )


def smooth_max(f: Array, temperature: float) -> Array:
    """Log-mean-exp of f (T,) at ``temperature`` (units of f): between
    max f - temperature log T and max f, -> max f as temperature -> 0, and
    equal to c for a constant signal c."""
    return temperature * (jax.nn.logsumexp(f / temperature) - math.log(f.shape[0]))


def low_pass(force: Array, alpha: float, start: Array) -> Array:
    """The bearings' filter (``bearings.low_pass``) over a force history
    (T, 3), from ``start``."""

    def one(load, f):
        load = bearings.low_pass(load, f, alpha)
        return load, load

    return lax.scan(one, start, force)[1]


@dataclasses.dataclass(frozen=True)
class Objective:
    """How a force history becomes the design objectives.

    temperature: of the smooth peaks, in deck weights M g (it is multiplied
    by the weight of the lattice design). capacity: F_d in deck weights
    (``bridge.bearing_capacity``). signal: "raw" (the per-step F of (13))
    or "filtered" (the bearings' low-pass, weight ``alpha``). skip: steps at
    the start left out of the peaks (the start-up of the filter).
    """

    temperature: float = 0.05
    capacity: float = 0.5
    signal: str = "raw"
    alpha: float = 1.0
    skip: int = 0
    quasi_steady: float = 0.25

    def __post_init__(self):
        if not 0 < self.quasi_steady <= 1:
            raise ValueError(
                f"Objective.quasi_steady is the last fraction of the steps, in (0, 1]; "
                f"got {self.quasi_steady}"
            )


def objectives(
    trace: Trace, obj: Objective, weight: float, dim: int = 2
) -> dict[str, Array]:
    """Objectives of a rollout, N (per metre in 2D); weight: the scale of the
    temperature and capacity, N (the lattice design's M g); dim: 2 or 3.

    smooth_peak_uplift: log-mean-exp of F_v over the steps; peak_uplift: the
    hard maximum. F_d = capacity * weight; margin, smooth_margin: peak F_v -
    F_d (positive: the bearings fail). smooth_peak_horizontal and
    peak_horizontal: of |F_h|, the smooth one of sqrt(|F_h|^2 + e^2) - e with
    e = 0.01 W, whose gradient at F_h = 0 is finite. mean_uplift: mean F_v.
    uplift_impulse: the time integral of the fluid's vertical push F_v + M g
    over the steps, N s (per metre in 2D). quasi_steady_uplift: mean F_v over
    the last ``obj.quasi_steady`` of the steps."""
    f = trace.force
    if obj.signal == "filtered":
        f = low_pass(f, obj.alpha, trace.start_load)
    elif obj.signal != "raw":
        raise ValueError(f"signal must be raw or filtered, got {obj.signal!r}")
    f = f[obj.skip :]
    fv = f[:, dim - 1]
    fh2 = jnp.sum(f[:, : dim - 1] ** 2, axis=1)
    temp = obj.temperature * weight
    eps = 0.01 * weight
    fh_smooth = jnp.sqrt(fh2 + eps * eps) - eps
    f_d = obj.capacity * weight
    smooth = smooth_max(fv, temp)
    peak = jnp.max(fv)
    return {
        "smooth_peak_uplift": smooth,
        "peak_uplift": peak,
        "smooth_margin": smooth - f_d,
        "margin": peak - f_d,
        "smooth_peak_horizontal": smooth_max(fh_smooth, temp),
        "peak_horizontal": jnp.sqrt(jnp.max(fh2)),
        "mean_uplift": jnp.mean(fv),
        "uplift_impulse": jnp.sum(fv + trace.weight) * trace.dt,
        "quasi_steady_uplift": jnp.mean(
            fv[-max(1, round(obj.quasi_steady * len(fv))) :]
        ),
    }


def objective(
    design: Design,
    params0: Params,
    state0: State,
    nbr0: NeighborList,
    setup: Setup,
    obj: Objective = Objective(),
    name: str = "smooth_peak_uplift",
) -> tuple[Array, dict[str, Array]]:
    """(objectives[name], (all objectives, error flags, overflow)) of the
    rollout of ``design``: the function to differentiate (``has_aux``).
    With ``setup.batched`` the value is the ensemble mean of the members'
    objectives[name] and aux holds each member's objectives and error
    flags ((B,) each), overflow that of any member, and
    aux["ensemble_mean"] the mean of every objective."""
    trace = rollout(design, params0, state0, nbr0, setup)

    def of(t):
        return objectives(t, obj, setup.family.weight, setup.family.dim)

    out = jax.vmap(of)(trace) if setup.batched else of(trace)
    aux = dict(out, error=trace.error, overflow=jnp.any(trace.overflow))
    if setup.batched:
        aux["ensemble_mean"] = {key: jnp.mean(v) for key, v in out.items()}
        return aux["ensemble_mean"][name], aux
    return out[name], aux


def value_and_grad(
    setup: Setup, obj: Objective = Objective(), name: str = "smooth_peak_uplift"
) -> Callable:
    """Jitted f(design, params0, state0, nbr0) -> ((value, aux), d value /
    d design),
    reverse mode through the checkpointed rollout."""

    def f(design, params0, state0, nbr0):
        return objective(design, params0, state0, nbr0, setup, obj, name)

    return jax.jit(jax.value_and_grad(f, has_aux=True))


def forward(
    setup: Setup, obj: Objective = Objective(), name: str = "smooth_peak_uplift"
) -> Callable:
    """Jitted f(design, params0, state0, nbr0) -> (value, aux) without
    derivatives."""

    def f(design, params0, state0, nbr0):
        return objective(design, params0, state0, nbr0, setup, obj, name)

    return jax.jit(f)


def directional(
    setup: Setup, obj: Objective = Objective(), name: str = "smooth_peak_uplift"
) -> Callable:
    """Jitted f(design, direction, params0, state0, nbr0) -> (value, d value along
    ``direction`` (a ``Design`` of per-parameter rates)): forward mode
    (``jax.jvp``), one rollout carrying one tangent, no stored history."""
    if setup.adjoint != "autodiff":
        raise ValueError(
            f"forward mode (jvp) is not defined through the {setup.adjoint!r} "
            "adjoints (custom_vjp): use a Setup with adjoint='autodiff'"
        )

    def f(design, direction, params0, state0, nbr0):
        def g(d):
            return objective(d, params0, state0, nbr0, setup, obj, name)[0]

        return jax.jvp(g, (design,), (direction,))

    return jax.jit(f)


@dataclasses.dataclass(eq=False)
class Case:
    """A scene ready for design studies (host side, from ``prepare``).

    cfg: its configuration.  sim: the ``Simulation`` that pre-ran it.
    params, state, nbr: the run's ``Params``, the state at ``t_start`` and a
    neighbour list for it.  family: the deck's design family.  default: the
    lattice design.  static, neighbours: the run's ``Static`` and neighbour
    search.  alpha: the bearings' filter weight per step
    (``bridge.filter_time``).  members: 0 for one start; B for an ensemble
    (``prepare_ensemble``: params, state and nbr stacked on a leading axis
    of B members, sim the ``batch.WaveBatch`` that pre-ran them).
    """

    cfg: Config
    sim: object
    params: Params
    state: State
    nbr: NeighborList
    family: DesignFamily
    static: Static
    neighbours: Neighbours
    alpha: float
    members: int = 0

    @property
    def default(self) -> Design:
        return self.family.default.astype(jnp.float64)

    @property
    def start(self) -> tuple:
        """(params, state, nbr): the arguments after the design of the
        functions ``value_and_grad``, ``forward`` and ``directional`` make."""
        return self.params, self.state, self.nbr

    def member(self, b: int) -> Case:
        """Member ``b`` of an ensemble as a case of one start (the same
        static layout and list capacity)."""
        from .batch import unstack

        if not self.members:
            raise ValueError("member() is for an ensemble (prepare_ensemble)")
        if not 0 <= b < self.members:
            raise ValueError(f"member {b} of an ensemble of {self.members}")
        params, state, nbr = (unstack(t, b) for t in self.start)
        return dataclasses.replace(self, params=params, state=state, nbr=nbr, members=0)

    def members_of(self, picked) -> Case:
        """The ensemble of the members ``picked`` (indices) of this one."""
        if not self.members:
            raise ValueError("members_of() is for an ensemble (prepare_ensemble)")
        rows = np.asarray(picked, int)
        if rows.size == 0 or rows.min() < 0 or rows.max() >= self.members:
            raise ValueError(
                f"members {rows.tolist()} of an ensemble of {self.members}"
            )
        params, state, nbr = (jax.tree.map(lambda a: a[rows], t) for t in self.start)
        return dataclasses.replace(
            self, params=params, state=state, nbr=nbr, members=len(rows)
        )

    def as_dtype(self, dtype) -> Case:
        """The same case with particle fields (x, v, p, n) and the fluid's
        params in ``dtype`` and a neighbour list allocated for them."""
        from .build import replace_dtype

        if self.members:
            raise ValueError("as_dtype() takes a case of one start: use member(b)")

        params, state = replace_dtype(self.params, self.state, dtype)
        nbr = self.neighbours.allocate(
            state.particles.x, int(self.nbr.idx.shape[1]) // 4
        )
        return dataclasses.replace(self, params=params, state=state, nbr=nbr)


def prepare(cfg: Config, t_start: float = 0.0, extra_capacity: int = 8) -> Case:
    """Build ``cfg`` (a bridge case) and run it, deck held at the lattice
    design, to ``t_start`` s (a multiple of ``time.save_dt``; 0: the initial
    state) with the ordinary chunked rollout; returns the ``Case`` whose state
    a design rollout starts from. The deck's bearings never fail in the
    pre-run (capacity set to inf)."""
    from .rollout import Simulation

    b = dataclasses.replace(cfg.bridge, bearing_capacity=math.inf)
    tm = cfg.time
    t_end = max(t_start, tm.save_dt)
    cfg = dataclasses.replace(cfg, bridge=b, time=dataclasses.replace(tm, t_end=t_end))
    sim = Simulation.from_config(cfg)
    family = DesignFamily.of(cfg, sim.static, sim.params, sim.state)
    if t_start > 0:
        sim.run(progress=False)
    nbr = sim.neighbours.allocate(sim.state.particles.x, extra_capacity)
    alpha = float(sim.params.bearings.alpha)
    return Case(
        cfg, sim, sim.params, sim.state, nbr, family, sim.static, sim.neighbours, alpha
    )


def prepare_ensemble(
    cfg: Config, heights, seeds=None, t_start: float = 0.0, extra_capacity: int = 8
) -> Case:
    """An ensemble of starts for design studies (host side): one member per
    reservoir height in ``heights`` (m), each with its own jitter of the
    fluid's start when ``seeds`` (one per member, ``scene.seed``; needs
    ``scene.jitter`` > 0) are given, built, padded and stacked by
    ``batch.WaveBatch`` (each member its own c (10); one shared dt) and
    run together, deck held at the lattice design, to ``t_start`` s.
    ``Setup.of`` the returned case makes batched rollouts, whose objective is
    the ensemble mean."""
    from .batch import WaveBatch, unstack

    b = dataclasses.replace(cfg.bridge, bearing_capacity=math.inf)
    cfg = dataclasses.replace(cfg, bridge=b)
    wb = WaveBatch.build(cfg, heights, seeds=seeds, extra_capacity=extra_capacity)
    family = DesignFamily.of(
        cfg, wb.static, unstack(wb.params, 0), unstack(wb.states, 0)
    )
    n_pre = int(round(t_start / wb.dt))
    if n_pre:
        wb.run(n_pre, chunk_steps=min(n_pre, 200))
    return Case(
        cfg,
        wb,
        wb.params,
        wb.states,
        wb.nbr,
        family,
        wb.static,
        wb.neighbours,
        float(np.asarray(wb.params.bearings.alpha)[0]),
        members=wb.size,
    )
