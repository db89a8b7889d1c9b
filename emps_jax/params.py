"""What a run is made of besides its evolving ``State``: ``Static`` and ``Params``.

The split follows what each part may vary under a transform:

* ``Static``: Python numbers, flags and NumPy arrays that fix shapes or pick
  code paths (dimension, the radii that set the neighbour reach, which terms
  are switched on, the leading rows each pass needs, which rows make up the
  bodies). ``fluid.make_step`` closes over it; changing it means a new step
  and a new compilation.
* ``Params``: a pytree of the physical numbers that the step reads at call
  time (rho0, nu, g, c, dt, the lattice reference values, the collision
  guard, the domain box, the bodies' mass properties and the bearings'
  capacities and filter). Any leaf can be batched with ``jax.vmap`` or
  differentiated with ``jax.grad`` without rebuilding the step.

``State`` (``state.py``) holds only what evolves. ``build.build`` makes all
three from a configuration.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
from jax import Array

from .bearings import BearingParams
from .kernels import Reference
from .rigid import BodyParams


@dataclasses.dataclass(frozen=True, eq=False)
class Static:
    """The shape- and code-fixing part of a run (closed over by the step).

    dim: 2 or 3.  l0: particle spacing, m (also the safe distance that
    replaces r = 0 in 1/r).  re_density, re_gradient, re_laplacian: the
    radii of (9), (2), (3), m.  viscous: nu > 0, the Laplacian (3) is summed.
    collision: the collision guard is on.  local_density: grad P is divided
    by rho_i of (9) instead of rho0.  rows: (moving, with pressure), the
    leading particle rows each pass needs (``fluid.row_counts``), None: all.
    body_rows: (M,) int32 particle rows of the rigid bodies.  body_of: (M,)
    int32 body of each.  n_bodies: B.  continuity: the fluid's number
    density is carried by the continuity counterpart of (9)
    (``numerics.scheme = "stabilised"``) instead of summed by (9) at every
    step; walls and bodies keep (9).  diffusion, shifting: the density
    diffusion and the particle shifting are on (stabilised scheme,
    coefficient > 0).  corrected_gradient: grad P by the corrective matrix
    (``numerics.gradient = "corrected"``) instead of (2).  drop_escaped: a fluid particle that leaves the domain
    is made inactive instead of stopping the run (``numerics.on_escape``).
    pair_adjoint: reverse mode of the pair sums (9), (2), (3) gathers instead
    of scatter-adding (``adjoints.py``; forward mode is then not defined;
    ``design.Setup(adjoint="gather")``).  surface_bearing_load: the bearings
    (16) compare the surface-integrated pressure plus the self-weight
    instead of the F of (13) (``bridge.bearing_load = "surface"``).
    round_positions: every position the step forms is rounded to float32
    (``numerics.round_positions``, a float64 run's diagnostic).
    """

    dim: int
    l0: float
    re_density: float
    re_gradient: float
    re_laplacian: float
    viscous: bool
    collision: bool
    local_density: bool
    rows: tuple[int, int] | None
    body_rows: np.ndarray
    body_of: np.ndarray
    n_bodies: int
    continuity: bool = False
    diffusion: bool = False
    shifting: bool = False
    corrected_gradient: bool = False
    round_positions: bool = False
    drop_escaped: bool = False
    pair_adjoint: bool = False
    surface_bearing_load: bool = False

    @property
    def cutoff(self) -> float:
        """The largest of the three radii, m: the neighbour list's reach."""
        return max(self.re_density, self.re_gradient, self.re_laplacian)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Params:
    """The physical numbers of a run, a pytree (step argument).

    Fluid leaves are in the run's dtype; ``bodies`` and ``bearings`` in
    float64 where x64 is on (as the bodies' state).

    rho0: kg/m^3.  nu: m^2/s.  gravity: (d,) m/s^2.  c: sound speed of (8),
    m/s (eq. 10).  dt: s.  ref_density, ref_gradient, ref_laplacian: the
    lattice references of (7), (6) and (3) at their radii.
    collision_distance: m.  restitution: of the collision guard.
    runaway_speed: m/s, a faster particle raises ``Error.RUNAWAY``.
    max_dropped: () the most fluid particles that may be dropped
    (``Static.drop_escaped``); one more raises ``Error.ESCAPED``.
    domain_lo, domain_hi: (d,) m, the box particles must stay in.
    bodies: mass properties and particle offsets (``rigid.BodyParams``).
    bearings: capacities and load filter (``bearings.BearingParams``).
    diffusion: delta of the density diffusion.  shifting: A of the particle
    shifting.  surface: div r below which a particle is at the free surface
    (not shifted).  All three are read by the stabilised scheme only.
    """

    rho0: Array
    nu: Array
    gravity: Array
    c: Array
    dt: Array
    ref_density: Reference
    ref_gradient: Reference
    ref_laplacian: Reference
    collision_distance: Array
    restitution: Array
    runaway_speed: Array
    max_dropped: Array
    domain_lo: Array
    domain_hi: Array
    bodies: BodyParams
    bearings: BearingParams
    diffusion: Array
    shifting: Array
    surface: Array

    def replace(self, **changes) -> Params:
        """A copy with the given fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)
