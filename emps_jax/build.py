"""One assembly path: a configuration -> (static, params, state, neighbours).

``build(cfg)`` is what ``Simulation``, ``WaveBatch`` and the design study
call; nothing else builds a run. It expands the bridge (if any) once, builds
the particles on the host (``scene.build``), derives c (10) and dt, and
returns the three parts of a run (``params.py``) with the neighbour search.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import bearings, bridge, kernels, rigid, scene
from .config import Config, ConfigError
from .fluid import row_counts
from .neighbours import Neighbours, builder_for
from .params import Params, Static
from .state import Particles, State, Tag


class Timing(NamedTuple):
    """Host numbers of a run's clock. dt: s.  save_every: steps per frame.
    n_frames: frames from t = 0 to t_end.  u_max: m/s and c: m/s of (10).
    limits: the largest stable dt of each kind, s (``time_step_limits``)."""

    dt: float
    save_every: int
    n_frames: int
    u_max: float
    c: float
    limits: dict


class Assembly(NamedTuple):
    """What ``build`` returns: the run's three parts and its neighbour
    search, then the host-side scene and clock."""

    static: Static
    params: Params
    state: State
    neighbours: Neighbours
    scene: scene.SceneParticles
    timing: Timing


def max_speed(cfg: Config, fluid_height: float) -> float:
    """u_max of (10), m/s: ``physics.u_max`` where the case sets it, else
    2 sqrt(g H), H the tallest fluid column (the dam-break front's speed)."""
    ph = cfg.physics
    return ph.u_max if ph.u_max > 0 else 2.0 * math.sqrt(ph.g * fluid_height)


def time_step_limits(cfg: Config, c: float, u_max: float) -> dict[str, float]:
    """Largest stable dt of each kind, s: acoustic (c dt/l0 <= max_courant),
    convective (u_max dt/l0 <= max_courant) and viscous (nu dt/l0^2 <= 1/(2d))."""
    nu, l0 = cfg.numerics, cfg.numerics.l0
    limits = {
        "acoustic": nu.max_courant * l0 / c,
        "convective": nu.max_courant * l0 / u_max,
    }
    if cfg.physics.nu > 0:
        limits["viscous"] = l0 * l0 / (2 * cfg.scene.dim * cfg.physics.nu)
    return limits


def timing(cfg: Config, fluid_height: float, dt: float | None = None) -> Timing:
    """c (10) and dt of a run: ``dt`` if given (a batch's shared step),
    else ``numerics.dt``, else ``numerics.courant`` of every limit; shrunk
    so that a whole number of steps fits in ``time.save_dt``. Raises
    ConfigError if a dt is past the stability limit (unless
    ``numerics.allow_unstable_dt``)."""
    nu, l0, save_dt = cfg.numerics, cfg.numerics.l0, cfg.time.save_dt
    u_max = max_speed(cfg, fluid_height)
    c = u_max / cfg.physics.mach
    limits = time_step_limits(cfg, c, u_max)
    given = dt if dt is not None else nu.dt
    if given > 0:
        worst = min(limits, key=limits.get)
        if given > limits[worst] and not nu.allow_unstable_dt:
            raise ConfigError(
                f"numerics.dt = {given:.3g} s is past the {worst} stability limit "
                f"{limits[worst]:.3g} s (acoustic Courant c dt/l0 = {c * given / l0:.3g} > "
                f"numerics.max_courant = {nu.max_courant}): lower numerics.dt, or set "
                "numerics.dt = 0 to choose it from numerics.courant"
            )
        step = given
    else:
        step = min(
            nu.courant * l0 / c,
            *(v * nu.courant / nu.max_courant for v in limits.values()),
        )
    step = save_dt / math.ceil(save_dt / step - 1e-9)
    save_every = round(save_dt / step)
    n_frames = round(cfg.time.t_end / save_dt)
    return Timing(step, save_every, n_frames, u_max, c, limits)


def _float64():
    return jnp.float64 if jax.config.jax_enable_x64 else jnp.float32


def body_parts(sp: scene.SceneParticles, l0: float, dim: int):
    """Host arrays of the bodies of ``sp``: (rows (M,), body of each (M,),
    BodyParams, centres of mass (B, 3))."""
    f64 = _float64()
    rows = np.nonzero(sp.body >= 0)[0].astype(np.int32)
    body_of = sp.body[rows].astype(np.int32)
    nb = len(sp.densities)
    rho = np.asarray(sp.densities, float)[body_of] if len(rows) else np.zeros(0)
    mass = rho * l0**dim
    total, com, inertia = np.zeros(nb), np.zeros((nb, 3)), np.zeros((nb, 3, 3))
    offset = np.zeros((len(rows), 3))
    for k in range(nb):
        mine = body_of == k
        m, g, i = rigid.mass_properties(sp.x[rows[mine]], mass[mine], l0, dim)
        total[k], com[k], inertia[k] = float(m), np.asarray(g), np.asarray(i)
        offset[mine, :dim] = sp.x[rows[mine]] - com[k, :dim]
    prm = rigid.BodyParams(
        mass=jnp.asarray(total, f64),
        inertia=jnp.asarray(inertia, f64),
        offset=jnp.asarray(offset, f64),
        particle_mass=jnp.asarray(mass, f64),
        inv_rho=jnp.asarray(1.0 / rho if len(rho) else rho, f64),
    )
    return rows, body_of, prm, com


def supports(cfg: Config, weight: np.ndarray, dt: float):
    """(BearingParams, held (B,)) of the bodies: the scene's free boxes are
    free; the bridge deck (the last body) stands on bearings of uplift
    capacity ``bridge.bearing_capacity`` and shear capacity
    ``bridge.shear_capacity`` (0: none) deck weights, its load low-passed
    over ``bridge.filter_time``."""
    nb, f64 = len(weight), _float64()
    cap, shear, held = np.full(nb, np.inf), np.full(nb, np.inf), np.zeros(nb, bool)
    alpha = 1.0
    if cfg.bridge.enabled:
        b = cfg.bridge
        held[-1] = True
        cap[-1] = b.bearing_capacity * weight[-1]
        if b.shear_capacity > 0:
            shear[-1] = b.shear_capacity * weight[-1]
        alpha = bearings.filter_weight(dt, b.filter_time)
    prm = bearings.BearingParams(
        capacity=jnp.asarray(cap, f64),
        shear_capacity=jnp.asarray(shear, f64),
        alpha=jnp.asarray(alpha, f64),
    )
    return prm, held


# div r of the free surface (``numerics.shifting_surface = 0``): DualSPHysics'
# thresholds, about 3/4 of the full-support values 2 and 3
SURFACE_DIVERGENCE = {2: 1.5, 3: 2.75}


def make_params(cfg: Config, sp: scene.SceneParticles, tm: Timing, bodies, bearing):
    """The ``Params`` pytree of a scene: fluid numbers in the run's dtype."""
    nu, dim, l0 = cfg.numerics, cfg.scene.dim, cfg.numerics.l0
    dtype = jnp.dtype(nu.dtype)

    def arr(v):
        return jnp.asarray(v, dtype)

    def reference(key):
        return kernels.Reference(
            *map(arr, kernels.lattice_reference(dim, l0, getattr(nu, key) * l0))
        )

    return Params(
        rho0=arr(cfg.physics.rho0),
        nu=arr(cfg.physics.nu),
        gravity=arr((0.0,) * (dim - 1) + (-cfg.physics.g,)),
        c=arr(tm.c),
        dt=arr(tm.dt),
        ref_density=reference("re_density"),
        ref_gradient=reference("re_gradient"),
        ref_laplacian=reference("re_laplacian"),
        collision_distance=arr(nu.collision_distance * l0),
        restitution=arr(nu.restitution),
        runaway_speed=arr(nu.runaway_speed * tm.u_max),
        max_dropped=jnp.asarray(
            int(nu.max_dropped * np.count_nonzero(sp.tag == Tag.FLUID)), jnp.int32
        ),
        domain_lo=arr(sp.domain_lo),
        domain_hi=arr(sp.domain_hi),
        bodies=bodies,
        bearings=bearing,
        diffusion=arr(nu.density_diffusion),
        shifting=arr(nu.shifting),
        surface=arr(nu.shifting_surface or SURFACE_DIVERGENCE[dim]),
    )


def initial_state(
    sp: scene.SceneParticles,
    com,
    held,
    load,
    dtype,
    carried: bool = False,
    position_dtype=None,
) -> State:
    """Particles of ``sp`` at rest (n = p = 0 until the first list), bodies
    at rest at ``com`` (B, 3), bearings ``held`` (B,) with the load filter
    starting from ``load`` (B, 3) N; ``carried``: the stabilised scheme's
    ``Particles.diffused``, zeros (None otherwise); positions in
    ``position_dtype`` (``dtype`` by default), the rest in ``dtype``."""
    f64 = _float64()
    n = sp.x.shape[0]
    return State(
        particles=Particles(
            x=jnp.asarray(sp.x, position_dtype or dtype),
            v=jnp.zeros(sp.x.shape, dtype),
            p=jnp.zeros(n, dtype),
            n=jnp.zeros(n, dtype),
            tag=jnp.asarray(sp.tag, jnp.int8),
            diffused=jnp.zeros(n, dtype) if carried else None,
        ),
        step=jnp.zeros((), jnp.int32),
        error=jnp.zeros((), jnp.int32),
        error_step=jnp.full((), -1, jnp.int32),
        rebuilds=jnp.zeros((), jnp.int32),
        bodies=rigid.Bodies.at_rest(com, f64),
        force=jnp.zeros((len(held), 3), f64),
        torque=jnp.zeros((len(held), 3), f64),
        bearings=bearings.Bearings.create(held, f64, load=load),
        pressure_force=jnp.zeros((len(held), 3), f64),
        dropped=jnp.zeros((), jnp.int32),
    )


def build(cfg: Config, dt: float | None = None) -> Assembly:
    """Everything a run of ``cfg`` needs (host side, no stepping).

    dt: s, a time step to use instead of the configuration's (a batch that
    shares one step); refused past the stability limit. Switches JAX to
    float64 if the case asks for it.
    """
    wide = cfg.numerics.dtype == "float64" or cfg.numerics.positions == "float64"
    if wide and not jax.config.jax_enable_x64:
        jax.config.update("jax_enable_x64", True)
    _, sp = bridge.scene_of(cfg)
    tm = timing(cfg, sp.fluid_height, dt)
    if cfg.scene.hydrostatic_start:
        # the blocks of scene.fluid only, not a bridge's generated water: the
        # squeeze of an open column misplaces the water around a deck inside
        # it (a held submerged deck then carried 30 % less than Archimedes,
        # +2 % without; tests/test_bridge.py)
        sp = scene.hydrostatic_start(sp, cfg, tm.c)
    nu, dim, l0 = cfg.numerics, cfg.scene.dim, cfg.numerics.l0
    rows, body_of, body_prm, com = body_parts(sp, l0, dim)
    weight = np.asarray(body_prm.mass, float) * cfg.physics.g
    bearing_prm, held = supports(cfg, weight, tm.dt)
    dead_load = np.zeros((len(weight), 3))
    dead_load[:, dim - 1] = -weight  # the filter starts from rest
    static = Static(
        dim=dim,
        l0=l0,
        re_density=nu.re_density * l0,
        re_gradient=nu.re_gradient * l0,
        re_laplacian=nu.re_laplacian * l0,
        viscous=cfg.physics.nu > 0,
        collision=nu.collision_distance > 0,
        local_density=nu.pressure_density == "local",
        rows=row_counts(sp.tag),
        body_rows=rows,
        body_of=body_of,
        n_bodies=len(weight),
        continuity=nu.scheme == "stabilised",
        diffusion=nu.scheme == "stabilised" and nu.density_diffusion > 0,
        shifting=nu.scheme == "stabilised" and nu.shifting > 0,
        corrected_gradient=nu.gradient == "corrected",
        round_positions=nu.round_positions == "float32",
        drop_escaped=nu.on_escape == "drop",
        surface_bearing_load=cfg.bridge.bearing_load == "surface",
    )
    neighbours = Neighbours(
        cutoff=static.cutoff,
        skin=nu.skin * l0,
        origin=sp.domain_lo,
        box=sp.domain_hi - sp.domain_lo,
        capacity_multiplier=nu.capacity_multiplier,
        rows=None if static.rows is None else static.rows[1],
        builder=builder_for(nu.neighbour_builder, len(sp.tag)),
    )
    params = make_params(cfg, sp, tm, body_prm, bearing_prm)
    if static.round_positions:  # as a float32 run starts
        sp = dataclasses.replace(sp, x=np.asarray(sp.x, np.float32).astype(float))
    state = initial_state(
        sp,
        com,
        held,
        dead_load,
        jnp.dtype(nu.dtype),
        static.continuity,
        jnp.dtype(nu.positions) if nu.positions else None,
    )
    return Assembly(static, params, state, neighbours, sp, tm)


def replace_dtype(params: Params, state: State, dtype) -> tuple[Params, State]:
    """(params, state) with the particle fields and the fluid's params in
    ``dtype`` (bodies and bearings keep theirs)."""
    pt = state.particles
    floats = ("x", "v", "p", "n", "diffused")  # diffused: None in the paper scheme
    pt = pt.replace(
        **{
            k: getattr(pt, k).astype(dtype)
            for k in floats
            if getattr(pt, k) is not None
        }
    )
    fluid_leaves = {
        f.name: jax.tree.map(lambda a: a.astype(dtype), getattr(params, f.name))
        for f in dataclasses.fields(Params)
        if f.name not in ("bodies", "bearings")
    }
    return params.replace(**fluid_leaves), state.replace(particles=pt)
