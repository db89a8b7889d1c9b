"""The explicit E-MPS step (Oochi et al. 2010; docs/method.md section 2).

    1. collision guard on pairs closer than collision_distance (at r^k)
    2. predict: u* = u^k + dt (nu <lap u> + g) (eq. 1, 3);  r* = r^k + dt u*
    3. number density at r* (9), pressure (8), for fluid and walls
    4. correct: u^{k+1} = u* - dt/rho <grad P> (eq. 2);  r^{k+1} = r* + dt (u^{k+1} - u*)
    5. rigid bodies: loads (13)(14), bearings (16), motion (11)(12)(15)

``make_step(static, neighbours)`` closes over what fixes shapes and returns a
pure function ``step(params, state, nbr) -> (state, nbr)``; the physical
numbers (``params.Params``) are its argument, so ``vmap`` and ``grad`` over
them need no new step.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import adjoints, bearings, kernels, rigid
from .neighbours import NeighborList, Neighbours
from .params import Params, Static
from .state import Error, Particles, State, Tag

StepFn = Callable[[Params, State, NeighborList], tuple[State, NeighborList]]


def density(n, n0, rho0):
    """rho = rho0 n / n0 (eq. 9), kg/m^3."""
    return rho0 * n / n0


def pressure(n, n0, rho0, c, has_pressure):
    """P = c^2 (rho - rho0) if rho > rho0 else 0 (eq. 8), rho of (9)."""
    rho = density(n, n0, rho0)
    return jnp.where(has_pressure & (rho > rho0), c * c * (rho - rho0), 0.0)


def has_pressure(tag):
    """Particles that get a pressure (8): fluid, walls and bodies."""
    return (tag == Tag.FLUID) | (tag == Tag.WALL) | (tag == Tag.RIGID)


def is_moving(tag):
    """Particles that the fluid step moves: fluid, and bodies (13) first
    move as fluid, then are projected onto their body's motion (15)."""
    return (tag == Tag.FLUID) | (tag == Tag.RIGID)


def make_step(
    static: Static,
    neighbours: Neighbours,
    update_list: bool = True,
    detach_list: bool = False,
    partition=None,
):
    """The jittable E-MPS step; see the module docstring.

    ``update_list`` False: the step never rebuilds the list itself (for
    ``vmap``, where jax-md's conditional rebuild would run in every step);
    the caller rebuilds it, and a particle that moved more than skin/2 since
    the last build raises ``Error.STALE_LIST``. ``detach_list``: the list
    is checked and rebuilt from ``lax.stop_gradient`` positions, so reverse
    mode carries no tangent for its reference positions (design studies).

    ``partition``: None on one device; inside ``shard_map`` (``sharded.py``)
    an object whose ``combine_bodies(a)`` turns each device's (M, ...) body
    rows into their owners' values on every device (the body rows are then
    the same everywhere before (13)-(15)), ``checked_tags(tag)`` marks the
    rows whose results are not kept (the halo) INACTIVE for the error
    checks and the count of dropped spray, ``total(n)`` sums a count and
    ``any_error(flags)`` ORs the flags over the devices.
    """

    def step(params: Params, state: State, nbr: NeighborList):
        pt = state.particles
        # 1-2. collision guard and predictor at r^k, (1) (3)
        nbr, rebuilt = _refreshed(neighbours, pt.x, nbr, update_list, 0, detach_list)
        v_star, x_star = predict(static, params, pt, nbr.idx)
        # 3. number density (9) and pressure (8) at r*
        nbr, rebuilt = _refreshed(
            neighbours, x_star, nbr, update_list, rebuilt, detach_list
        )
        if static.continuity:  # stabilised: n carried, with diffusion
            n, p = carried_density(static, params, x_star, nbr.idx, pt)
            sums = stabilised_sums(static, params, x_star, n, p, nbr.idx, pt.tag)
            grad_p = sums["grad_p"]
        else:
            n, p = density_and_pressure(static, params, x_star, nbr.idx, pt.tag)
            grad_p = pressure_gradient(static, params, x_star, p, nbr.idx, pt.tag)
        # 4. pressure gradient (2) and correction, then shifting (stabilised)
        x_new, v_new = correct(static, params, x_star, v_star, n, grad_p, pt.tag)
        if static.shifting:
            x_new = shifted(static, params, x_new, v_new, sums["shift"], pt.tag)
        combine = None
        if partition is not None:  # each body row from the slab that owns it
            combine = partition.combine_bodies
            x_new, v_new, n, p = (
                _combined(a, static.body_rows, combine) for a in (x_new, v_new, n, p)
            )
        # 5. rigid bodies: loads (13)(14), bearings (16), motion (11)(12)(15)
        surface = surface_pressure_force(static, x_star, p, nbr.idx, pt.tag, combine)
        bodies, held, force, torque, x_new, v_new = move_bodies(
            static, params, state, x_new, v_new, surface
        )
        new = pt.replace(x=stored(static, x_new), v=v_new, p=p, n=n)
        if static.continuity:
            new = new.replace(diffused=pt.diffused + sums["diffused"])
        checked = _checked(
            static, params, state, new, update_list, neighbours, nbr, partition
        )
        return state.replace(
            **checked,
            step=state.step + 1,
            rebuilds=state.rebuilds + rebuilt,
            bodies=bodies,
            force=force,
            torque=torque,
            bearings=held,
            pressure_force=surface.astype(state.pressure_force.dtype),
        ), nbr

    return step


def _combined(a, rows, combine):
    """a with its body ``rows`` replaced by ``combine(a[rows])``."""
    return a.at[rows].set(combine(a[rows]))


def _checked(
    static,
    params,
    state: State,
    new: Particles,
    update_list,
    neighbours,
    nbr,
    partition=None,
):
    """The end of a step: escaped spray dropped (``numerics.on_escape``),
    the error flags raised and the first step that raised one; returns the
    State fields particles, dropped, error and error_step."""
    dropped, kept, total = state.dropped, None, None
    if partition is not None:  # the rows whose results are kept
        kept = partition.checked_tags(new.tag) != Tag.INACTIVE
        total = partition.total
    if static.drop_escaped:  # spray that left the domain leaves the run
        new, dropped = drop_escaped(new, params, dropped, kept, total)
    seen = new
    if partition is not None:
        seen = new.replace(tag=partition.checked_tags(new.tag))
    error = detect_errors(seen, params)
    if not update_list:
        error = error | stale_list(neighbours, seen, nbr)
    if partition is not None:
        error = partition.any_error(error)
    first = (state.error_step < 0) & (error != 0)
    return {
        "particles": new,
        "dropped": dropped,
        "error": state.error | error,
        "error_step": jnp.where(first, state.step + 1, state.error_step),
    }


def _refreshed(neighbours: Neighbours, x, nbr, update_list: bool, rebuilt, detach):
    """The list checked against ``x`` (rebuilt in place if a particle moved
    more than skin/2, when ``update_list``), and the rebuild count + 1 if
    it was rebuilt."""
    if not update_list:
        return nbr, rebuilt
    new = neighbours.update(lax.stop_gradient(x) if detach else x, nbr)
    moved = jnp.any(new.reference_position != nbr.reference_position)
    return new, rebuilt + moved.astype(jnp.int32)


def _rows(static: Static, n: int) -> tuple[int, int]:
    """(moving, with pressure) rows of the passes (all n where unordered)."""
    return (n, n) if static.rows is None else static.rows


def predict(static: Static, params: Params, pt: Particles, idx):
    """Steps 1-2: the collision guard's velocity change and the viscous and
    gravity acceleration (1), (3) at r^k; returns (u*, r*), (N, d)."""
    n_all = pt.x.shape[0]
    sums = predictor_sums(static, params, pt.x, pt.v, pt.tag, idx)
    sums = {k: kernels.pad_rows(a, n_all) for k, a in sums.items()}
    accel = params.gravity.astype(pt.v.dtype)
    v = pt.v
    if static.viscous:
        scale = kernels.laplacian_scale(static.dim, params.ref_laplacian)
        accel = accel + params.nu * scale * sums["lap"]
    if static.collision:
        v = v + sums["hit"]
    v_star = jnp.where(is_moving(pt.tag)[:, None], v + params.dt * accel, 0.0)
    return v_star, stored(static, pt.x + params.dt * v_star)


def stored(static: Static, x):
    """Positions x (N, d) as the run keeps them: rounded to float32 and back
    with ``numerics.round_positions`` (a float64 run that shares float32's
    position rounding but not its arithmetic), else x itself. Differences
    of nearby float32 numbers are exact, so the pairs' x_j - x_i are then
    those a float32 run forms from the same positions."""
    return x.astype(jnp.float32).astype(x.dtype) if static.round_positions else x


def predictor_sums(static: Static, params: Params, x, v, tag, idx) -> dict:
    """The predictor's sums over the pairs of the moving rows, in one pass:
    "lap", sum (u_j - u_i) w(r) (eq. 3, unscaled), and "hit", the collision
    guard's velocity change, each (rows, d); only the terms that are
    switched on. x, v: (N, d) m, m/s."""
    rows = _rows(static, x.shape[0])[0]

    def terms(pairs, v_i, v_j):
        dv = kernels.difference(v_j, v_i)
        out = {}
        if static.viscous:
            out["lap"] = kernels.laplacian_term(pairs, dv, static.re_laplacian)
        if static.collision:
            out["hit"] = kernels.collision_term(
                pairs, dv, params.collision_distance, params.restitution
            )
        return out

    if static.pair_adjoint:  # the collision guard is off (adjoints.check)
        if not static.viscous:
            return {}
        return {
            "lap": adjoints.laplacian_sum(
                x, idx, tag, v, static.re_laplacian, static.l0, rows
            )
        }
    on = {"lap": static.viscous, "hit": static.collision}
    init = {k: jnp.zeros_like(v[:rows]) for k in on if on[k]}
    return kernels.field_sum(terms, x, v, tag, idx, rows, init, static.l0)


def density_and_pressure(static: Static, params: Params, x, idx, tag):
    """Number density n (9) and pressure P (8) of fluid, wall and body
    particles; dummies and padding get P = 0 (and dummy rows, past the rows
    with pressure, n = 0). Returns (n, p), each (N,)."""
    rows = _rows(static, x.shape[0])[1]
    if static.pair_adjoint:
        n = adjoints.density_sum(x, idx, tag, static.re_density, static.l0, rows)
    else:
        n = kernels.number_density(
            x, idx, tag, static.re_density, static.l0, rows, params.rho0.dtype
        )
    n = kernels.pad_rows(n, x.shape[0])
    p = pressure(n, params.ref_density.n0, params.rho0, params.c, has_pressure(tag))
    return n, p


def carried_density(static: Static, params: Params, x_star, idx, pt: Particles):
    """Step 3 of the stabilised scheme at r*: the fluid's number density
    carried by the continuity counterpart of (9) with a density diffusion,
    and the pressure (8) of it; the paper's density pass, nothing added.

    The continuity equation of (9), dn_i/dt = sum w'(r) e_ij . (u_j - u_i),
    is the time derivative of (9)'s sum, so what it carries is n9 (9) at r*
    plus what the diffusion has added since the start: n = n9 + C, where
    ``pt.diffused`` is C (``stabilised_sums`` adds to it in every step).
    Integrating it so, rather than step by step with the rate, makes it
    exact in time and costs no pass of its own: the rate form needed a
    second pass over each step's correction move (1.53x the paper step,
    2D 90 k float32, timed in turns).

    Walls and bodies keep (9) (carrying theirs let the wall pressure
    drift). The carried n is not clamped at n0: a clamp ratchets it up,
    every expansion below n0 forgotten and every compression kept (Lobovsky
    sensor 1 at H/l0 = 40 read +3.1 rho g H too high). Returns (n*, P*),
    each (N,)."""
    n9, _ = density_and_pressure(static, params, x_star, idx, pt.tag)
    fluid = pt.tag == Tag.FLUID
    n = jnp.where(fluid, n9 + pt.diffused, n9)
    n0 = params.ref_density.n0
    return n, pressure(n, n0, params.rho0, params.c, has_pressure(pt.tag))


def stabilised_sums(static: Static, params: Params, x_star, n, p, idx, tag) -> dict:
    """Step 4 of the stabilised scheme, one pass over the moving rows at r*,
    taken a column of the list at a time (``kernels.column_sum``: 1.22x the
    paper step where row by row it cost 1.48x, in one run of
    ``experiments/bench/stabilised_forms.py`` at commit 5580bdf):

    * "grad_p": <grad P> of (2), (N, d) Pa/m, each neighbour's P formed
      from its n by (8), so that one gather of n serves this and the
      diffusion (with a gather of P and one of n the pass cost 1.30x the
      paper step, 2D 90 k float32, timed in turns);
    * "diffused": the number density that the density diffusion
      D = delta h c <lap (n - n_hydrostatic)> between fluid particles adds
      in this step, dt D, (N,) (Fourtakas et al. 2019's form, h = r_e/2,
      the Laplacian (3)); 0 with the diffusion off;
    * "shift": the shifting direction, (N, d): the concentration gradient
      of the Wendland kernel over the support r_e of (9), 0 at the free
      surface (div r below ``params.surface``, ``surface_treated``); None
      with the shifting off."""
    n_all, dim = x_star.shape[0], static.dim
    rows = _rows(static, n_all)[0]
    n0, rho0, c = params.ref_density.n0, params.rho0, params.c
    # n_j - n_i of a hydrostatic field, per unit (g . (x_j - x_i)): n0 / c^2
    hydro = n0 / (c * c)
    own_fluid = (tag[:rows] == Tag.FLUID)[:, None]

    def terms(pairs, own, nb):
        p_j = pressure(nb["n"], n0, rho0, c, has_pressure(pairs.tag_j))
        out = {
            "grad_p": kernels.gradient_term(pairs, own["p"] + p_j, static.re_gradient)
        }
        if static.diffusion:
            dn = (
                nb["n"]
                - own["n"]
                - hydro * kernels.dot(tuple(params.gravity), pairs.dx)
            )
            both = own_fluid & (pairs.tag_j == Tag.FLUID)
            out["diff"] = kernels.density_diffusion_term(
                pairs, dn, both, static.re_laplacian
            )
        if static.shifting:
            out["grad_c"] = kernels.concentration_gradient_term(
                pairs, static.re_density, dim
            )
            out["div_r"] = kernels.position_divergence_term(
                pairs, static.re_density, dim
            )
        return out

    vector, zeros = jnp.zeros((rows, dim), p.dtype), jnp.zeros(rows, p.dtype)
    init = {"grad_p": vector}
    if static.diffusion:
        init["diff"] = zeros
    if static.shifting:
        init |= {"grad_c": vector, "div_r": zeros}
    fields = {"n": n, "p": p}
    sums = kernels.column_sum(terms, x_star, fields, tag, idx, rows, init, static.l0)
    sums = {k: kernels.pad_rows(a, n_all) for k, a in sums.items()}
    fluid = tag == Tag.FLUID
    out = {
        "grad_p": kernels.gradient_scale(dim, params.ref_gradient) * sums["grad_p"],
        "diffused": jnp.zeros_like(n),
        "shift": None,
    }
    if static.diffusion:
        h = 0.5 * static.re_density
        lap = kernels.laplacian_scale(dim, params.ref_laplacian) * sums["diff"]
        step = params.dt * params.diffusion * h * c * lap
        out["diffused"] = jnp.where(fluid, step, 0.0)
    if static.shifting:
        grad_c = static.l0**dim * sums["grad_c"]
        full = kernels.position_divergence_reference(dim, static.l0, static.re_density)
        div_r = dim * sums["div_r"] / full
        out["shift"] = surface_treated(grad_c, div_r, fluid, params.surface, dim)
    return out


def surface_treated(grad_c, div_r, fluid, surface, dim: int):
    """The shifting direction with Lind et al. (2012)'s free-surface
    treatment as written here: 0 at the surface (div r < ``surface``); near
    it (div r below the midpoint of ``surface`` and the bulk value d) the
    part of grad C tangential to the surface, whose normal is taken as
    -grad C / |grad C|; the whole grad C in the bulk.

    With the normal taken from grad C itself, that tangential part is nil
    (to round-off), so the band is not shifted either: in effect the
    surface threshold is the midpoint (1.75 in 2D). A tangential shift
    there needs a normal estimated apart from grad C (left for a change
    that reruns the stabilised results). On a lattice the band is empty
    (the second row in already reads div r > 1.8 in 2D); it fills where
    the surface is disordered. grad_c (N, d), div_r (N,), fluid (N,) bool."""
    size2 = jnp.sum(grad_c * grad_c, axis=1, keepdims=True)
    normal = grad_c / jnp.sqrt(jnp.maximum(size2, 1e-30))
    along = jnp.sum(grad_c * normal, axis=1, keepdims=True) * normal
    near = (div_r < 0.5 * (surface + dim))[:, None]
    treated = jnp.where(near, grad_c - along, grad_c)
    return jnp.where((fluid & (div_r >= surface))[:, None], treated, 0.0)


def shifted(static: Static, params: Params, x_new, v_new, grad_c, tag):
    """Particle shifting (Lind et al. 2012 in Skillen et al. 2013's form,
    as DualSPHysics): r += -A h |u| dt grad C for fluid particles off the
    free surface (``grad_c`` is 0 elsewhere), h = l0; velocities unchanged.
    grad_c: (N, d) 1/m. Returns r, (N, d)."""
    speed = jnp.sqrt(jnp.sum(v_new * v_new, axis=1, keepdims=True))
    move = -params.shifting * static.l0 * speed * params.dt * grad_c
    return x_new + jnp.where((tag == Tag.FLUID)[:, None], move, 0.0)


def pressure_gradient(static: Static, params: Params, x_star, p, idx, tag):
    """<grad P> over the moving rows at r*, (N, d) Pa/m (0 past them): (2),
    or with ``numerics.gradient = "corrected"`` the corrected gradient
    (``kernels.corrected_gradient``)."""
    rows = _rows(static, x_star.shape[0])[0]
    if static.pair_adjoint:  # the paper's (2) (adjoints.check)
        total = adjoints.gradient_sum(
            x_star, idx, tag, p, static.re_gradient, static.l0, rows
        )
        scale = kernels.gradient_scale(static.dim, params.ref_gradient)
        return kernels.pad_rows(scale * total, x_star.shape[0])
    grad_p = kernels.pressure_gradient(
        x_star,
        idx,
        tag,
        p,
        static.re_gradient,
        params.ref_gradient,
        static.l0,
        rows,
        corrected=static.corrected_gradient,
    )
    return kernels.pad_rows(grad_p, x_star.shape[0])


def correct(static: Static, params: Params, x_star, v_star, n, grad_p, tag):
    """Step 4: u^{k+1} = u* - dt/rho <grad P> (2), r^{k+1} = r* + dt du;
    body particles take the push with their body's density. grad_p: (N, d)
    Pa/m. Returns (r^{k+1}, u^{k+1}), (N, d)."""
    dtype = v_star.dtype
    if static.local_density:
        rho = density(n, params.ref_density.n0, params.rho0)
        inv_rho = 1.0 / jnp.maximum(rho, params.rho0)
    else:
        inv_rho = jnp.full(n.shape, 1.0, dtype) / params.rho0
    # a body particle receives the fluid's push -<grad P> l0^d whatever its density
    inv_rho = inv_rho.at[static.body_rows].set(params.bodies.inv_rho.astype(dtype))
    dv = jnp.where(is_moving(tag)[:, None], -params.dt * grad_p * inv_rho[:, None], 0.0)
    return x_star + params.dt * dv, v_star + dv


def move_bodies(static: Static, params: Params, state: State, x_new, v_new, surface):
    """Step 5: the momentum of the body particles -> loads (13)(14), the
    bearing check (16), body motion (11)(12) and particle placement (15).
    surface: (B, 3) the surface-integrated pressure force
    (``surface_pressure_force``), which the bearings compare, plus each
    body's self-weight, where ``static.surface_bearing_load``; the motion
    always takes the F of (13). Returns (bodies, bearings, F (B, 3),
    N (B, 3), x, v with the body particles placed)."""
    rows, dim = static.body_rows, static.dim
    force, torque = rigid.loads(
        state.bodies,
        params.bodies,
        static.body_of,
        _pad3(state.particles.v[rows]),
        _pad3(v_new[rows]),
        params.dt,
        planar=dim == 2,
    )
    load = force
    if static.surface_bearing_load:
        gravity = _pad3(params.gravity[None, :].astype(force.dtype))
        load = surface.astype(force.dtype) + params.bodies.mass[:, None] * gravity
    held = bearings.update(state.bearings, params.bearings, load, state.step, dim)
    bodies, xb, vb = rigid.move(
        state.bodies, params.bodies, force, torque, static.body_of, params.dt, held.held
    )
    x_new = x_new.at[rows].set(xb[:, :dim].astype(x_new.dtype))
    v_new = v_new.at[rows].set(vb[:, :dim].astype(v_new.dtype))
    return bodies, held, force, torque, x_new, v_new


def surface_pressure_force(static: Static, x, p, idx, tag, combine=None):
    """The fluid pressure integrated over each body's wetted surface, (B, 3)
    N (N/m in 2D): sum over body particles i and fluid neighbours j of
    P_j w(r_ij) (x_i - x_j) / r_ij, times l0^(d-1) / S, where S
    (``kernels.surface_sum``) makes a flat lattice face in a uniform P carry
    exactly P l0^(d-1) per face particle. Independent of the momentum
    exchange of (13): it reads the fluid's pressures, not the body
    particles' velocity change, and it holds for one-layer plates (each
    side's fluid pushes on it). x, p: (N, d), (N,) at r*. It runs over the
    body rows only: 0.3-0.8 % of a bridge-section step (81 of 17 955 rows).
    combine: as ``make_step``'s ``partition.combine_bodies`` (across slabs)."""
    rows, dim = static.body_rows, static.dim
    if static.n_bodies == 0 or len(rows) == 0:
        return jnp.zeros((static.n_bodies, 3), p.dtype)
    pairs = kernels.pairs_of_rows(x, idx, tag, rows, static.l0, p.dtype)
    wet = pairs.valid & (pairs.tag_j == Tag.FLUID)
    coef = jnp.where(wet, p[pairs.j] * kernels.weight(pairs.r, static.re_density), 0.0)
    push = [-jnp.sum(coef * d / pairs.r, axis=1) for d in pairs.dx]  # (M,) each
    push = jnp.stack(push, axis=1)
    if combine is not None:
        push = combine(push)
    per_body = jax.ops.segment_sum(push, static.body_of, static.n_bodies)
    area = static.l0 ** (dim - 1) / kernels.surface_sum(
        dim, static.l0, static.re_density
    )
    return _pad3(per_body * area)


def stale_list(neighbours: Neighbours, pt: Particles, nbr: NeighborList):
    """``Error.STALE_LIST`` if an active particle moved more than skin/2
    since the list was built (the step did not rebuild it), else 0."""
    moved = neighbours.moved2(pt.x, nbr)
    stale = jnp.max(jnp.where(pt.tag != Tag.INACTIVE, moved, 0.0))
    return jnp.where(stale > (0.5 * neighbours.skin) ** 2, int(Error.STALE_LIST), 0)


def with_pressure(static: Static, params: Params, pt: Particles, nbr) -> Particles:
    """Particles with n and p evaluated at their positions (for frame 0):
    n of (9), from which the stabilised scheme carries the fluid's."""
    n, p = density_and_pressure(static, params, pt.x, nbr.idx, pt.tag)
    return pt.replace(n=n, p=p)


def with_diffused(static: Static, params: Params, pt: Particles, nbr) -> Particles:
    """Particles whose stabilised ``diffused`` part is recovered from n, as
    n - (9) at their positions, for the fluid (after a restart: frames keep
    n, not its parts)."""
    n9, _ = density_and_pressure(static, params, pt.x, nbr.idx, pt.tag)
    return pt.replace(diffused=jnp.where(pt.tag == Tag.FLUID, pt.n - n9, 0.0))


def row_counts(tag: np.ndarray) -> tuple[int, int] | None:
    """(moving, with pressure): the leading rows that the step's passes need
    when particles are ordered fluid/rigid, then walls, then the rest (as
    ``scene.build`` orders them); None (all rows) where they are not."""
    tag = np.asarray(tag)
    moving = int(np.sum((tag == Tag.FLUID) | (tag == Tag.RIGID)))
    with_p = moving + int(np.sum(tag == Tag.WALL))
    ordered = np.all(
        (tag[:moving] == Tag.FLUID) | (tag[:moving] == Tag.RIGID)
    ) and np.all(tag[moving:with_p] == Tag.WALL)
    return (moving, with_p) if ordered else None


def _pad3(a):
    """(M, d) -> (M, 3) with zero z in 2D."""
    return jnp.pad(a, ((0, 0), (0, 3 - a.shape[1])))


def outside_domain(x, params: Params):
    """(N,) bool: the particles at x (N, d) outside the domain box."""
    return jnp.any((x < params.domain_lo) | (x > params.domain_hi), axis=1)


def drop_escaped(pt: Particles, params: Params, dropped, kept=None, total=None):
    """Make the fluid particles outside the domain inactive: tag INACTIVE,
    at rest, P = n = 0, parked at the nearest point of the domain box (so the
    neighbour search keeps its grid); they take part in no sum from then on.
    If that would take the count past ``params.max_dropped``, none is
    dropped and ``detect_errors`` stops the run with the escape message.
    Bodies, walls and dummies are never dropped. Across slabs only the
    ``kept`` rows (N,) bool count, ``total`` summing the count over the
    devices. Returns (particles, count)."""
    lo, hi = params.domain_lo, params.domain_hi
    out = (pt.tag == Tag.FLUID) & outside_domain(pt.x, params)
    new = jnp.sum(out if kept is None else out & kept, dtype=jnp.int32)
    count = dropped + (new if total is None else total(new))
    out = out & (count <= params.max_dropped)
    gone = out[:, None]
    new = pt.replace(
        x=jnp.where(gone, jnp.clip(pt.x, lo, hi), pt.x),
        v=jnp.where(gone, 0.0, pt.v),
        p=jnp.where(out, 0.0, pt.p),
        n=jnp.where(out, 0.0, pt.n),
        tag=jnp.where(out, jnp.int8(Tag.INACTIVE), pt.tag),
    )
    return new, jnp.where(count <= params.max_dropped, count, dropped)


def detect_errors(pt: Particles, params: Params):
    """Error flags of a particle set: NaN, a particle outside the domain, a
    particle faster than the runaway speed. Returns a () int32 array."""
    active = pt.tag != Tag.INACTIVE
    finite = (
        jnp.all(jnp.isfinite(pt.x))
        & jnp.all(jnp.isfinite(pt.v))
        & jnp.all(jnp.isfinite(pt.p))
    )
    outside = jnp.any(active & outside_domain(pt.x, params))
    speed2 = jnp.max(jnp.where(active, jnp.sum(pt.v * pt.v, axis=1), 0.0))
    flags = (
        jnp.where(finite, 0, int(Error.NAN))
        | jnp.where(outside, int(Error.ESCAPED), 0)
        | jnp.where(speed2 > params.runaway_speed**2, int(Error.RUNAWAY), 0)
    )
    return flags.astype(jnp.int32)
