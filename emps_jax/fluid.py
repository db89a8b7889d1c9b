"""The explicit E-MPS step (Oochi et al. 2010; method.md section 2).

    1. collision guard on pairs closer than collision_distance (at r^k)
    2. predict: u* = u^k + dt (nu <lap u> + g) (eq. 1, 3);  r* = r^k + dt u*
    3. number density at r* (9), pressure (8), for fluid and walls
    4. correct: u^{k+1} = u* - dt/rho <grad P> (eq. 2);  r^{k+1} = r* + dt (u^{k+1} - u*)

``make_step`` closes over static parameters and returns a pure function
``step(state, nbr) -> (state, nbr)``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from . import bearings, kernels, rigid
from .config import Config, ConfigError
from .neighbours import NeighborList, Neighbours
from .state import BodyParticles, Error, Particles, State, Tag


@dataclasses.dataclass(frozen=True)
class FluidParams:
    """Static numbers of one run, derived from the configuration (SI units)."""

    dim: int
    l0: float
    dt: float
    rho0: float
    nu: float
    gravity: tuple[float, ...]  # (d,) m/s^2
    c: float  # sound speed (eq. 10)
    u_max: float
    re_density: float  # m
    re_gradient: float
    re_laplacian: float
    ref_density: kernels.Reference  # n0 with re_density (eq. 7)
    ref_gradient: kernels.Reference  # n0_grad with re_gradient (eq. 6)
    ref_laplacian: kernels.Reference  # n0, lambda0 with re_laplacian (eq. 3)
    local_density: bool  # divide grad P by rho_i (eq. 9) instead of rho0
    collision_distance: float  # m, 0: off
    restitution: float
    runaway_speed: float  # m/s
    domain_lo: tuple[float, ...]
    domain_hi: tuple[float, ...]
    pair_block: int = 0  # numerics.pair_block (0: auto, ``pair_block``)
    pair_layout: str = "split"  # numerics.pair_layout

    @property
    def pair_split(self) -> bool:
        """``kernels.field_sum``'s split for numerics.pair_layout."""
        return self.pair_layout == "split"

    @property
    def courant(self) -> float:
        """Acoustic Courant number c dt / l0."""
        return self.c * self.dt / self.l0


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


def make_params(
    cfg: Config, domain_lo, domain_hi, fluid_height: float, save_dt: float
) -> FluidParams:
    """Derive c (eq. 10), dt and the reference densities; dt is shrunk so that
    a whole number of steps fits in ``save_dt``. Raises ConfigError if a given
    dt is past the stability limit (unless numerics.allow_unstable_dt)."""
    ph, nu, dim, l0 = cfg.physics, cfg.numerics, cfg.scene.dim, cfg.numerics.l0
    u_max = ph.u_max if ph.u_max > 0 else 2.0 * math.sqrt(ph.g * fluid_height)
    c = u_max / ph.mach
    limits = time_step_limits(cfg, c, u_max)
    if nu.dt > 0:
        dt = nu.dt
        worst = min(limits, key=limits.get)
        if dt > limits[worst] and not nu.allow_unstable_dt:
            raise ConfigError(
                f"numerics.dt = {dt:.3g} s is past the {worst} stability limit "
                f"{limits[worst]:.3g} s (acoustic Courant c dt/l0 = {c * dt / l0:.3g} > "
                f"numerics.max_courant = {nu.max_courant}): lower numerics.dt, or set "
                "numerics.dt = 0 to choose it from numerics.courant"
            )
    else:
        dt = min(
            nu.courant * l0 / c,
            *(v * nu.courant / nu.max_courant for v in limits.values()),
        )
    dt = save_dt / math.ceil(save_dt / dt - 1e-9)
    gravity = (0.0,) * (dim - 1) + (-ph.g,)
    re = {k: getattr(nu, f"re_{k}") * l0 for k in ("density", "gradient", "laplacian")}
    return FluidParams(
        dim=dim,
        l0=l0,
        dt=dt,
        rho0=ph.rho0,
        nu=ph.nu,
        gravity=gravity,
        c=c,
        u_max=u_max,
        re_density=re["density"],
        re_gradient=re["gradient"],
        re_laplacian=re["laplacian"],
        ref_density=kernels.lattice_reference(dim, l0, re["density"]),
        ref_gradient=kernels.lattice_reference(dim, l0, re["gradient"]),
        ref_laplacian=kernels.lattice_reference(dim, l0, re["laplacian"]),
        local_density=nu.pressure_density == "local",
        collision_distance=nu.collision_distance * l0,
        restitution=nu.restitution,
        runaway_speed=nu.runaway_speed * u_max,
        domain_lo=tuple(float(v) for v in domain_lo),
        domain_hi=tuple(float(v) for v in domain_hi),
        pair_block=nu.pair_block,
        pair_layout=nu.pair_layout,
    )


def pressure(n, n0: float, rho0: float, c: float, has_pressure):
    """P = c^2 (rho - rho0) if rho > rho0 else 0 (eq. 8), rho = rho0 n / n0 (eq. 9)."""
    rho = rho0 * n / n0
    return jnp.where(has_pressure & (rho > rho0), c * c * (rho - rho0), 0.0)


def density_and_pressure(x, idx, tag, params: FluidParams, rows: int | None = None):
    """Number density n (9) and pressure P (8) of fluid and wall particles;
    dummies and padding get P = 0. Returns (n, p), each (N,). ``rows``: only
    the first rows are evaluated (the others, dummies, get n = 0)."""
    rows = x.shape[0] if rows is None else rows
    n = kernels.number_density(
        x, idx, tag, params.re_density, params.l0, rows, split=params.pair_split
    )
    n = _pad_rows(n, x.shape[0])
    has_pressure = (tag == Tag.FLUID) | (tag == Tag.WALL) | (tag == Tag.RIGID)
    return n, pressure(n, params.ref_density.n0, params.rho0, params.c, has_pressure)


def with_pressure(pt: Particles, nbr: NeighborList, params: FluidParams) -> Particles:
    """Particles with n and p evaluated at their positions (for frame 0)."""
    n, p = density_and_pressure(pt.x, nbr.idx, pt.tag, params)
    return dataclasses.replace(pt, n=n, p=p)


StepFn = Callable[[State, NeighborList], tuple[State, NeighborList]]


def make_step(
    params: FluidParams,
    neighbours: Neighbours,
    tag=None,
    update_list: bool = True,
    block: int | None = None,
) -> StepFn:
    """The jittable E-MPS step for ``params``; see the module docstring.
    ``tag`` (N,) (host array, optional): the particles' tags, from which the
    passes learn how many leading rows they need (``row_counts``): the
    predictor and the gradient run over the moving particles only, number
    density over those and the walls; dummy rows are skipped (their n is 0).
    ``update_list`` False: the step never rebuilds the list itself (for
    ``vmap``, where jax-md's conditional rebuild would run in every step);
    the caller rebuilds it, and a particle that moved more than skin/2 since
    the last build raises ``Error.STALE_LIST``. ``block``: list columns that
    the predictor and gradient passes visit at once (``kernels.field_sum``;
    None: ``pair_block(params.pair_block)``). The
    passes hold vectors as ``params.pair_layout`` says (``kernels.field_sum``)."""
    dt, dim = params.dt, params.dim
    safe_r = params.l0
    split = params.pair_split
    rows = None if tag is None else row_counts(tag)

    def step(state: State, nbr: NeighborList) -> tuple[State, NeighborList]:
        pt = state.particles
        tag, x, v = pt.tag, pt.x, pt.v
        n_all = x.shape[0]
        n_moving, n_pressure = (n_all, n_all) if rows is None else rows
        dtype = x.dtype
        fluid = tag == Tag.FLUID
        moving = fluid | (tag == Tag.RIGID)  # bodies move as fluid first (13)
        members = state.members
        columns = pair_block(params.pair_block) if block is None else block

        # 1-2. collision guard and predictor at r^k, in one pass over the pairs.
        ref0 = nbr.reference_position
        if update_list:
            nbr = neighbours.update(x, nbr)
        ref1 = nbr.reference_position

        sums = predictor_sums(params, x, v, tag, nbr.idx, n_moving, columns, split)
        sums = {k: _pad_rows(a, n_all) for k, a in sums.items()}
        lap_scale = 2.0 * dim / (params.ref_laplacian.lambda0 * params.ref_laplacian.n0)
        accel = jnp.asarray(params.gravity, dtype)
        if "lap" in sums:
            accel = accel + params.nu * lap_scale * sums["lap"]
        if "hit" in sums:
            v = v + sums["hit"]
        v_star = jnp.where(moving[:, None], v + dt * accel, 0.0)
        x_star = x + dt * v_star

        # 3. number density (9) and pressure (8) at r*.
        if update_list:
            nbr = neighbours.update(x_star, nbr)
        rebuilt = jnp.any(ref0 != ref1).astype(jnp.int32)
        rebuilt += jnp.any(ref1 != nbr.reference_position).astype(jnp.int32)
        n, p = density_and_pressure(x_star, nbr.idx, tag, params, n_pressure)
        n0 = params.ref_density.n0

        # 4. pressure gradient (2) and correction.
        grad_p = kernels.pressure_gradient(
            x_star,
            nbr.idx,
            tag,
            p,
            params.re_gradient,
            params.ref_gradient,
            safe_r,
            n_moving,
            columns,
            split,
        )
        grad_p = _pad_rows(grad_p, n_all)
        if params.local_density:
            inv_rho = 1.0 / (params.rho0 * jnp.maximum(n / n0, 1.0))
        else:
            inv_rho = jnp.full(n.shape, 1.0 / params.rho0, dtype)
        # a body particle receives the fluid's push -<grad P> l0^d whatever its density
        inv_rho = inv_rho.at[members.index].set(members.inv_rho.astype(dtype))
        dv = jnp.where(moving[:, None], -dt * grad_p * inv_rho[:, None], 0.0)
        v_new = v_star + dv
        x_new = x_star + dt * dv

        # 5. rigid bodies: momentum of their particles -> loads (13)(14), the
        # bearing check (16), body motion and particle placement (11)(12)(15).
        force, torque = rigid.loads(
            state.bodies,
            members.body,
            members.mass,
            members.offset,
            _pad3(pt.v[members.index]),
            _pad3(v_new[members.index]),
            dt,
            planar=dim == 2,
        )
        held = bearings.update(state.bearings, force, state.step, dim)
        bodies, xb, vb = rigid.move(
            state.bodies, force, torque, members.body, members.offset, dt, held.held
        )
        x_new = x_new.at[members.index].set(xb[:, :dim].astype(dtype))
        v_new = v_new.at[members.index].set(vb[:, :dim].astype(dtype))

        new = dataclasses.replace(pt, x=x_new, v=v_new, p=p, n=n)
        error = jnp.asarray(detect_errors(new, params), jnp.int32)
        if not update_list:
            moved = neighbours.moved2(x_new, nbr)
            stale = jnp.max(jnp.where(tag != Tag.INACTIVE, moved, 0.0))
            error = error | jnp.where(
                stale > (0.5 * neighbours.skin) ** 2, int(Error.STALE_LIST), 0
            )
        first = (state.error_step < 0) & (error != 0)
        return (
            State(
                particles=new,
                step=state.step + 1,
                error=state.error | error,
                error_step=jnp.where(first, state.step + 1, state.error_step),
                rebuilds=state.rebuilds + rebuilt,
                bodies=bodies,
                members=members,
                force=force,
                torque=torque,
                bearings=held,
            ),
            nbr,
        )

    return step


def predictor_sums(
    params: FluidParams, x, v, tag, idx, rows: int, block: int, split: bool
) -> dict:
    """The predictor's sums over the pairs of the first ``rows`` rows of idx,
    in one pass: "lap", sum (u_j - u_i) w(r) (eq. 3, unscaled), and "hit",
    the collision guard's velocity change, each (rows, d); only the terms
    that are switched on (nu > 0, collision_distance > 0). x, v: (N, d) m,
    m/s; block, split: ``kernels.field_sum``."""

    def terms(pairs, v_i, v_j):
        dv = kernels.difference(v_j, v_i)
        out = {}
        if params.nu > 0:
            out["lap"] = kernels.laplacian_term(pairs, dv, params.re_laplacian)
        if params.collision_distance > 0:
            out["hit"] = kernels.collision_term(
                pairs, dv, params.collision_distance, params.restitution
            )
        return out

    on = {"lap": params.nu > 0, "hit": params.collision_distance > 0}
    init = {k: jnp.zeros_like(v[:rows]) for k in on if on[k]}
    return kernels.field_sum(terms, x, v, tag, idx, rows, init, params.l0, block, split)


def pair_block(setting: int) -> int:
    """List columns per iteration of the predictor and gradient passes:
    ``setting`` (``numerics.pair_block``) if
    positive, else one fused pass over the whole list, the fastest measured
    with the split layout and one reduction per pass (``kernels.sum_pairs``)
    at every size, 2D lists about 30 wide and 3D about 100 wide: steps
    1.1-1.6x faster than with blocks of 4, 8 or 16 columns
    (``experiments/bench/blocks.py``). Blocks bound the (rows, block)
    intermediates where memory is short."""
    return setting if setting > 0 else kernels.FUSED


def _pad_rows(a, n: int):
    """(R, ...) -> (n, ...) with zero rows appended."""
    return jnp.pad(a, ((0, n - a.shape[0]),) + ((0, 0),) * (a.ndim - 1))


def row_counts(tag: np.ndarray) -> tuple[int, int]:
    """(moving, with pressure): the leading rows that the step's passes need
    when particles are ordered fluid/rigid, then walls, then the rest (as
    ``scene.build`` orders them); all N rows where they are not."""
    tag = np.asarray(tag)
    n = len(tag)
    moving = int(np.sum((tag == Tag.FLUID) | (tag == Tag.RIGID)))
    pressure = moving + int(np.sum(tag == Tag.WALL))
    ordered = np.all(
        (tag[:moving] == Tag.FLUID) | (tag[:moving] == Tag.RIGID)
    ) and np.all(tag[moving:pressure] == Tag.WALL)
    return (moving, pressure) if ordered else (n, n)


def _pad3(a):
    """(M, d) -> (M, 3) with zero z in 2D."""
    return jnp.pad(a, ((0, 0), (0, 3 - a.shape[1])))


def detect_errors(pt: Particles, params: FluidParams):
    """Error flags of a particle set: NaN, a particle outside the domain, a
    particle faster than the runaway speed. Returns a () int array."""
    active = pt.tag != Tag.INACTIVE
    finite = (
        jnp.all(jnp.isfinite(pt.x))
        & jnp.all(jnp.isfinite(pt.v))
        & jnp.all(jnp.isfinite(pt.p))
    )
    lo = jnp.asarray(params.domain_lo, pt.x.dtype)
    hi = jnp.asarray(params.domain_hi, pt.x.dtype)
    outside = jnp.any(active[:, None] & ((pt.x < lo) | (pt.x > hi)))
    speed2 = jnp.max(jnp.where(active, jnp.sum(pt.v * pt.v, axis=1), 0.0))
    return (
        jnp.where(finite, 0, int(Error.NAN))
        | jnp.where(outside, int(Error.ESCAPED), 0)
        | jnp.where(speed2 > params.runaway_speed**2, int(Error.RUNAWAY), 0)
    )


def initial_state(
    sp,
    densities: tuple[float, ...],
    l0: float,
    dtype,
    supports=None,
    g=9.81,
    load_alpha=1.0,
) -> State:
    """Particles at rest as built by ``scene.build`` (sp), with rigid bodies of
    the given densities (kg/m^3, one per body) made from their particles.
    ``supports``: (B, 2) uplift and shear capacity of each body's bearings in
    its own weights M g (inf: never fails; 0 shear: none; None or NaN rows:
    a free body); g in m/s^2; load_alpha: the bearings' filter weight
    (``bearings.py``)."""
    x, tag = sp.x, sp.tag
    n, dim = x.shape
    index = np.nonzero(sp.body >= 0)[0].astype(np.int32)
    body = sp.body[index]
    rho = np.asarray(densities, float)[body] if len(index) else np.zeros(0)
    mass = rho * l0**dim
    nb = len(densities)
    com = np.zeros((nb, 3))
    inertia = np.zeros((nb, 3, 3))
    offset = np.zeros((len(index), 3))
    total = np.zeros(nb)
    for k in range(nb):
        mine = body == k
        total[k], com[k], inertia[k] = rigid.mass_properties(
            x[index[mine]], mass[mine], l0, dim
        )
        offset[mine, :dim] = x[index[mine]] - com[k, :dim]
    if dim == 2:  # a 2D body rotates about z only
        inertia[:, 2, :2] = inertia[:, :2, 2] = 0.0
    f64 = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    bodies = rigid.Bodies(
        x=jnp.asarray(com, f64),
        q=jnp.tile(jnp.asarray([1.0, 0.0, 0.0, 0.0], f64), (nb, 1)),
        v=jnp.zeros((nb, 3), f64),
        omega=jnp.zeros((nb, 3), f64),
        mass=jnp.asarray(total, f64),
        inertia=jnp.asarray(inertia, f64),
    )
    weight = total * g
    dead_load = np.zeros((nb, 3))
    dead_load[:, dim - 1] = -weight  # the filter starts from rest
    sup = np.full((nb, 2), np.nan)
    if supports is not None and nb:
        sup = np.asarray(supports, float).reshape(nb, 2)
    held = ~np.isnan(sup[:, 0])
    cap = np.where(held, sup[:, 0] * weight, np.inf)
    shear = np.where(held & (sup[:, 1] > 0), sup[:, 1] * weight, np.inf)
    members = BodyParticles(
        index=jnp.asarray(index),
        body=jnp.asarray(body, jnp.int32),
        offset=jnp.asarray(offset, f64),
        mass=jnp.asarray(mass, f64),
        inv_rho=jnp.asarray(1.0 / rho if len(rho) else rho, f64),
    )
    return State(
        particles=Particles(
            x=jnp.asarray(x, dtype),
            v=jnp.zeros(x.shape, dtype),
            p=jnp.zeros(n, dtype),
            n=jnp.zeros(n, dtype),
            tag=jnp.asarray(tag, jnp.int8),
        ),
        step=jnp.zeros((), jnp.int32),
        error=jnp.zeros((), jnp.int32),
        error_step=jnp.full((), -1, jnp.int32),
        rebuilds=jnp.zeros((), jnp.int32),
        bodies=bodies,
        members=members,
        force=jnp.zeros((nb, 3), f64),
        torque=jnp.zeros((nb, 3), f64),
        bearings=bearings.Bearings.create(
            cap, shear, held, f64, load=dead_load, alpha=load_alpha
        ),
    )
