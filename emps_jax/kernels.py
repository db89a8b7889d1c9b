"""Particle interaction models of E-MPS: weights (4)(5), reference values (6)(7),
number density (9), pressure gradient (2), Laplacian (3) and the collision guard.

Radii ``re`` are in metres. Neighbour sums run over a dense (N, K) index array
``idx`` in jax-md's convention: ``idx[i, k] == N`` marks an empty slot. They
visit all the columns of ``idx`` in one fused pass (``field_sum``), the
fastest measured on CPU in 2D and 3D for the paper's passes
(``CHANGELOG.md``: blocks of 4-16 columns were 1.1-1.6x slower). The
stabilised pass, with much arithmetic a pair, was faster a column at a
time, in loops over the rows that LLVM vectorises (``column_sum``).

How a pass is written decides its speed on CPU more than what it computes
(``CHANGELOG.md``, measured pass by pass before the other layouts were removed):

* vectors on pairs are split by component (``Vector``: d arrays shaped like
  the pairs' r), gathered one coordinate at a time, not held as (R, K, d)
  arrays, whose minor axis of 2 or 3 XLA handles poorly;
* all the sums of a pass are one variadic reduction (``sum_pairs``), so that
  XLA evaluates the terms once per pair in one loop rather than once per
  output component, with their shared parts stored between.
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax

from .state import Tag


def _where(r):
    """np.where for NumPy input (host-side lattice sums in double precision),
    else jnp.where."""
    return np.where if isinstance(r, (np.ndarray, float)) else jnp.where


def weight_gradient(r, re):
    """w_grad(r) = re/r - r/re for r < re, else 0 (eq. 4). r > 0."""
    return _where(r)(r < re, re / r - r / re, 0.0)


def weight(r, re):
    """w(r) = re/r + r/re - 2 for r < re, else 0 (eq. 5). r > 0."""
    return _where(r)(r < re, re / r + r / re - 2.0, 0.0)


def weight_slope(r, re):
    """dw/dr = -re/r^2 + 1/re for r < re, else 0 (the derivative of eq. 5)."""
    return _where(r)(r < re, -re / r**2 + 1.0 / re, 0.0)


def lattice_offsets(dim: int, reach: float) -> np.ndarray:
    """(K, d) integer offsets of the square (2D) or cubic (3D) lattice
    neighbours j != i of one site closer than ``reach`` (in lattice units)."""
    k = math.ceil(reach)
    grid = np.array(list(itertools.product(range(-k, k + 1), repeat=dim)), float)
    r = np.sqrt(np.sum(grid * grid, axis=1))
    return grid[(r > 0) & (r < reach)]


def lattice_neighbours(dim: int, l0: float, reach: float):
    """The lattice neighbours of one site within ``reach`` (m) at spacing
    l0 (m): their (K, d) offsets in lattice units and (K,) distances, m."""
    off = lattice_offsets(dim, reach / l0)
    return off, l0 * np.sqrt(np.sum(off * off, axis=1))


class Reference(NamedTuple):
    """Reference values on a perfectly filled lattice, eqs. (6), (7) and lambda0.

    n0: sum of w (eq. 7).  n0_grad: sum of w_grad (eq. 6).
    lambda0: sum r^2 w / sum w, m^2.
    """

    n0: float
    n0_grad: float
    lambda0: float


def lattice_reference(dim: int, l0: float, re: float) -> Reference:
    """Sums (6), (7) and lambda0 over a square (2D) or cubic (3D) lattice of
    spacing l0 around one particle, all neighbours j != i with r < re."""
    _, r = lattice_neighbours(dim, l0, re)
    w = weight(r, re)
    # summed in lattice order, one term at a time, as the references always were
    n0 = sum(w.tolist(), 0.0)
    n0_grad = sum(weight_gradient(r, re).tolist(), 0.0)
    return Reference(
        n0=n0, n0_grad=n0_grad, lambda0=sum((r * r * w).tolist(), 0.0) / n0
    )


def gradient_scale(dim: int, ref: Reference):
    """d / n0_grad, the factor of the pressure-gradient sum (eq. 2)."""
    return dim / ref.n0_grad


def laplacian_scale(dim: int, ref: Reference):
    """2d / (lambda0 n0), the factor of the Laplacian sum (eq. 3)."""
    return 2.0 * dim / (ref.lambda0 * ref.n0)


# A vector on pairs: a tuple of d arrays shaped like the pairs' r.
Vector = tuple


def components(a: Array) -> tuple:
    """(M, d) -> d arrays (M,): a vector field split by component."""
    return tuple(a[:, c] for c in range(a.shape[1]))


def difference(a: Vector, b: Vector) -> Vector:
    """a - b, component by component."""
    return tuple(u - v for u, v in zip(a, b, strict=True))


def dot(a: Vector, b: Vector) -> Array:
    """sum over components of a * b (shaped like one component)."""
    return sum(u * v for u, v in zip(a, b, strict=True))


def scaled(coef: Array, a: Vector) -> Vector:
    """coef * a, component by component (coef shaped like one component)."""
    return tuple(coef * u for u in a)


class Pairs(NamedTuple):
    """Geometry of each of the first R particles with its K listed
    neighbours (fields (R, K)).

    dx: x_j - x_i, m, a ``Vector``.  r: |x_j - x_i|, m, with a safe value (not 0) where
    ``valid`` is False; r2: its square, m^2.  valid: the slot holds a real
    pair.  j: neighbour index, clipped to N - 1 on empty slots.  tag_j: the
    neighbour's tag.

    Compare distances as r2 against a squared radius where r itself is not
    needed: a second comparison on r made XLA split the predictor pass into
    six loops with the gathers stored between (2D 90 k, timed in turns: the
    pass compiled alone 22-28 ms against 10-11, the whole step 23.3 against
    21.2 ms).
    """

    dx: Vector
    r: Array
    r2: Array
    valid: Array
    j: Array
    tag_j: Array


def pairs_of(x: Array, idx: Array, tag: Array, safe_r: float, dtype=None) -> Pairs:
    """Pairs of the first R particles with their neighbours in idx (R, K)
    (N marks an empty slot), R <= N: the rows of the list that a pass needs
    (particles are ordered fluid, rigid, wall, dummy, so the moving ones and
    those with pressure are leading rows). x: (N, d); tag: (N,).

    Empty slots and coincident particles get r = safe_r, so that 1/r stays
    finite in the forward pass and in gradients (guard before dividing).
    dx is d arrays shaped like r, gathered one coordinate at a time: XLA on
    CPU handles a minor axis of 2 or 3 poorly (the 2D 90 k gradient pass
    19.5 -> 9.7 ms against one (R, K, d) gather, ``CHANGELOG.md``).

    dtype: that of the pair arithmetic, x's by default; a float32 run that
    keeps float64 positions (``numerics.positions``) forms x_j - x_i in
    float64 and rounds only the difference.
    """
    rows = idx.shape[0]
    return _pairs(x, idx, lambda c: c[:rows, None], tag, safe_r, dtype)


def _pairs(x: Array, idx: Array, own, tag: Array, safe_r: float, dtype=None) -> Pairs:
    """Pairs of the rows of idx (R, K); own(c): a coordinate (N,) at those
    rows, (R, 1)."""
    n = x.shape[0]
    j = jnp.minimum(idx, n - 1)
    dtype = x.dtype if dtype is None else dtype
    dx = tuple((c[j] - own(c)).astype(dtype) for c in components(x))
    r2 = dot(dx, dx)
    valid = (idx < n) & (r2 > 0.0)
    r2 = jnp.where(valid, r2, safe_r * safe_r)
    return Pairs(dx=dx, r=jnp.sqrt(r2), r2=r2, valid=valid, j=j, tag_j=tag[j])


def pairs_of_rows(
    x: Array, idx: Array, tag: Array, rows, safe_r: float, dtype=None
) -> Pairs:
    """``pairs_of`` for the particles ``rows`` (M,) int (any rows, e.g. the
    bodies'), with their neighbours in idx (N, K)."""
    return _pairs(x, idx[rows], lambda c: c[rows][:, None], tag, safe_r, dtype)


def surface_sum(dim: int, l0: float, re: float) -> float:
    """S = sum over lattice offsets o with o_z >= 1 of o_z (o_z l0 / r) w(r),
    r = |o| l0: the sum of w(r_ij) (x_i - x_j).n / r_ij over the pairs
    (i in a solid half-lattice, j in a fluid half-lattice) per face particle,
    which ``fluid.surface_pressure_force`` divides by (o_z pairs share each
    offset across the face)."""
    off, r = lattice_neighbours(dim, l0, re)
    up = off[:, -1] >= 1
    oz, r = off[up, -1], r[up]
    return float(np.sum(oz * (oz * l0 / r) * weight(r, re)))


def pad_rows(a: Array, n: int) -> Array:
    """(R, ...) -> (n, ...) with zero rows appended: a pass's sums over its
    leading rows (or their cotangent) as a field of all n particles."""
    return jnp.pad(a, ((0, n - a.shape[0]),) + ((0, 0),) * (a.ndim - 1))


def _split(tree):
    """Every (M, d) leaf of a pytree as d (M,) arrays."""
    return jax.tree.map(lambda a: components(a) if a.ndim == 2 else a, tree)


@jax.custom_jvp
def sum_pairs(terms: tuple) -> tuple:
    """Each (R, K, ...) array of ``terms`` summed over its pairs (axis 1), all
    in one variadic reduction: XLA then evaluates the terms once per pair in
    one loop instead of once per output with the shared parts stored
    between (the 2D 90 k predictor pass alone 29 -> 11 ms, timed in turns).
    Derivatives are those of plain sums (``jnp.sum``)."""
    zeros = tuple(jnp.zeros((), a.dtype) for a in terms)

    def add(a, b):
        return tuple(u + v for u, v in zip(a, b, strict=True))

    return tuple(lax.reduce(terms, zeros, add, (1,)))


@sum_pairs.defjvp
def _sum_pairs_jvp(primals, tangents):
    (terms,), (dterms,) = primals, tangents
    return sum_pairs(terms), tuple(jnp.sum(t, axis=1) for t in dterms)


def field_sum(term, x, fields, tag, idx, rows: int, init, safe_r: float):
    """sum over neighbours of term(pairs, f_i, f_j) for the first ``rows`` rows
    of idx, in one fused pass over the whole list; returns a pytree shaped
    like ``init`` (rows, ...).

    fields: a pytree of per-particle arrays, (N,) scalars (pressures) or
    (N, d) vectors (velocities), that ``term`` sees at the pair's own end
    (f_i, (rows, 1)) and at its neighbours (f_j, (rows, K)), vectors as a
    ``Vector``; x: (N, d); idx: (R_list, K), R_list >= rows. ``term``
    returns a pytree shaped like ``init`` whose (rows, d) leaves are
    ``Vector``s of pairs. The pairs' arithmetic is in init's dtype.
    """
    return _neighbour_sums(term, x, fields, tag, idx, rows, init, safe_r, _by_row)


def column_sum(term, x, fields, tag, idx, rows: int, init, safe_r: float):
    """``field_sum`` taken one column of the list at a time: a ``lax.scan``
    over idx's K columns adds each row's k-th neighbour's terms to the
    sums, ``term`` seeing pairs (and f_j) shaped (rows, 1).

    Where ``field_sum``'s one loop runs row by row, scalar (its sum over a
    row's neighbours is a float sum LLVM may not reorder, so it is not
    vectorised), this form's loops run over the rows, which LLVM
    vectorises; it pays for that by storing each column's shared values
    and reading and writing the sums once per column. It was the faster
    form for the stabilised pass, which carries much arithmetic a pair:
    the stabilised step (``fluid.stabilised_sums``) cost 1.22x the paper
    step at 2D 90 k float32 with its pass by columns and 1.48x row by
    row, in turns in one run (``experiments/bench/stabilised_forms.md``
    at commit 5580bdf; 1.13x and 1.34x in its committed, slower run).
    The paper's passes, with less arithmetic a pair, gained nothing by
    columns there (1.01x). The sums agree with ``field_sum``'s to
    round-off, not to the bit. Each term's leaves are cast to init's
    dtype (a scan's carry keeps its dtype; ``field_sum`` would promote)."""
    return _neighbour_sums(term, x, fields, tag, idx, rows, init, safe_r, _by_column)


def _neighbour_sums(term, x, fields, tag, idx, rows, init, safe_r, sums_of):
    """What ``field_sum`` and ``column_sum`` share: the pairs' terms of the
    list's rows (``sums_of(terms_of, idx, acc)`` adds them to acc, where
    ``terms_of(idx_part)`` evaluates ``term`` on the pairs of some of the
    list's columns, all its rows: (rows, k)), then the (rows, d) sums stacked."""
    fields, acc = _split(fields), _split(init)
    dtype = jax.tree.leaves(init)[0].dtype
    own = jax.tree.map(lambda a: a[:rows, None], fields)

    def terms_of(part):
        pairs = pairs_of(x, part, tag, safe_r, dtype)
        return term(pairs, own, jax.tree.map(lambda a: a[pairs.j], fields))

    sums = sums_of(terms_of, idx[:rows], acc)
    return jax.tree.map(
        lambda a, s: jnp.stack(s, axis=1) if a.ndim == 2 else s, init, sums
    )


def _by_row(terms_of, idx, acc):
    """acc plus the sums of all the pairs of idx (rows, K): one variadic
    reduction over the pairs (``sum_pairs``)."""
    leaves, tree = jax.tree.flatten(terms_of(idx))
    return jax.tree.map(
        jnp.add, acc, jax.tree.unflatten(tree, sum_pairs(tuple(leaves)))
    )


def _by_column(terms_of, idx, acc):
    """acc plus the sums of all the pairs of idx (rows, K), added one column
    at a time, in column order."""

    def add_column(acc, column):
        terms = terms_of(column[:, None])
        return jax.tree.map(lambda a, t: a + t[:, 0].astype(a.dtype), acc, terms), None

    return lax.scan(add_column, acc, idx.T)[0]


def pushes(tag: Array) -> Array:
    """Particles that take part in the gradient and Laplacian sums: fluid,
    walls and bodies (not dummies, not padding)."""
    return (tag == Tag.FLUID) | (tag == Tag.WALL) | (tag == Tag.RIGID)


def is_fixed(tag: Array) -> Array:
    """Particles that never move: walls and dummies."""
    return (tag == Tag.WALL) | (tag == Tag.DUMMY)


def density_term(pairs: Pairs, re: float) -> Array:
    """w(r_ij) over every neighbour but padding; summed, eq. (9)'s n_i."""
    return jnp.where(is_listed(pairs), weight(pairs.r, re), 0.0)


def is_listed(pairs: Pairs) -> Array:
    """Pairs with a real neighbour (not an empty slot, not padding)."""
    return pairs.valid & (pairs.tag_j != Tag.INACTIVE)


def density_diffusion_term(pairs: Pairs, dn: Array, fluid_pair: Array, re: float):
    """(n_j - n_i) w(r) over fluid-fluid pairs, dn: n_j - n_i with its
    hydrostatic part already removed (Fourtakas et al. 2019), shaped like
    pairs.r; summed and scaled by 2d / (lambda0 n0) it is the Laplacian (3)
    of the dynamic number density."""
    return jnp.where(pairs.valid & fluid_pair, dn * weight(pairs.r, re), 0.0)


def wendland_slope(r, support: float, dim: int):
    """dW/dr of the Wendland C2 kernel of ``support`` 2h (m), 1/m^(d+1):
    W = alpha (1 - q/2)^4 (2q + 1), q = r/h, alpha = 7/(4 pi h^2) in 2D and
    21/(16 pi h^3) in 3D; dW/dr = -5 alpha q (1 - q/2)^3 / h, 0 past 2h.
    Bounded at r -> 0, unlike the MPS weights (4)(5), so a close pair does
    not throw its particles apart when it sets a shift."""
    h = 0.5 * support
    alpha = 7.0 / (4.0 * math.pi * h**2) if dim == 2 else 21.0 / (16.0 * math.pi * h**3)
    q = r / h
    return _where(r)(q < 2.0, -5.0 * alpha * q * (1.0 - 0.5 * q) ** 3 / h, 0.0)


def concentration_gradient_term(pairs: Pairs, support: float, dim: int) -> Vector:
    """-W'(r) (x_j - x_i) / r over every neighbour but padding, W the
    Wendland kernel (``wendland_slope``); summed and multiplied by the
    particle volume l0^d, the gradient of the particle concentration
    C_i = sum_j V_j W(r_ij) (as DualSPHysics computes it), which shifting
    moves particles against."""
    slope = wendland_slope(pairs.r, support, dim)
    return scaled(jnp.where(is_listed(pairs), -slope / pairs.r, 0.0), pairs.dx)


def position_divergence_term(pairs: Pairs, support: float, dim: int) -> Array:
    """-r W'(r) over every neighbour but padding; summed and divided by its
    lattice value (``position_divergence_reference``) times d: div r, d in
    the bulk and less at a free surface."""
    slope = wendland_slope(pairs.r, support, dim)
    return jnp.where(is_listed(pairs), -pairs.r * slope, 0.0)


def position_divergence_reference(dim: int, l0: float, support: float) -> float:
    """sum of -r W'(r) over a full lattice's neighbours (``position_divergence_term``)."""
    _, r = lattice_neighbours(dim, l0, support)
    return float(np.sum(-r * wendland_slope(r, support, dim)))


def gradient_term(pairs: Pairs, p_sum: Array, re: float) -> Array:
    """(P_j + P_i) (x_j - x_i) / r^2 w_grad(r) over ``pushes`` neighbours;
    summed and scaled by d / n0_grad, eq. (2). p_sum: P_i + P_j of each pair,
    Pa, shaped like pairs.r. Returns a ``Vector``."""
    mask = pairs.valid & pushes(pairs.tag_j)
    # r**2, not pairs.r2: dividing by r2 here had XLA split this pass (the
    # fusion test in tests/test_kernels.py)
    coef = jnp.where(mask, p_sum * weight_gradient(pairs.r, re) / pairs.r**2, 0.0)
    return scaled(coef, pairs.dx)


def neighbourhood_minimum(x, idx, tag, p, re: float, rows: int, safe_r: float) -> Array:
    """P_hat_i = min(P_i, P_j over the ``pushes`` neighbours closer than re)
    of the first ``rows`` rows (Koshizuka & Oka 1996): (rows,) Pa. (The
    list reaches re + skin; without the radius P_hat would hang on the
    skin and on when the list was built.)"""
    pairs = pairs_of(x, idx[:rows], tag, safe_r, p.dtype)
    mask = pairs.valid & pushes(pairs.tag_j) & (pairs.r2 < re * re)
    least = jnp.min(jnp.where(mask, p[pairs.j], jnp.inf), axis=1)
    return jnp.minimum(p[:rows], least)


def corrected_gradient_terms(pairs: Pairs, dp: Array, re: float) -> dict:
    """The pair terms of the corrected gradient over ``pushes`` neighbours:
    "dp", dp w_grad(r) (x_j - x_i) / r^2 (a ``Vector``), and "m",
    the d(d+1)/2 distinct entries of w_grad(r) (x_j - x_i)(x_j - x_i)^T / r^2
    (row by row, upper triangle). dp: P_j - P_hat_i of each pair, Pa (>= 0:
    every pair pushes its particles apart, as (2) does)."""
    mask = pairs.valid & pushes(pairs.tag_j)
    coef = jnp.where(mask, weight_gradient(pairs.r, re) / pairs.r**2, 0.0)
    dim = len(pairs.dx)
    m = tuple(
        coef * pairs.dx[a] * pairs.dx[b] for a in range(dim) for b in range(a, dim)
    )
    return {"dp": scaled(coef * dp, pairs.dx), "m": m}


# det C at or below which a particle's neighbours span too little of the
# space for the corrective matrix (splash, a pair on a line): the
# uncorrected P_j - P_hat_i sum instead
CORRECTION_FLOOR = 0.2


def corrected_gradient(dp_sum: Array, m_sum: tuple, dim: int, ref: Reference):
    """<grad P>_i = C_i^-1 d/n0_grad sum_j (P_j - P_hat_i) (x_j - x_i)/r^2 w_grad,
    C_i = d/n0_grad sum_j (x_j - x_i)(x_j - x_i)^T / r^2 w_grad: Koshizuka
    & Oka (1996)'s gradient with the corrective matrix of Khayyer & Gotoh
    (2011). C = I on a full lattice; the P_hat_i term is what (2)'s P_i
    term is, but of size (P_i - P_hat_i) ~ |grad P| l0 instead of P_i (a
    held deck's buoyancy errs by +4 to +44 % with (2), docs/loads.md).
    Where det C <= ``CORRECTION_FLOOR``, C = I.
    dp_sum (R, d), m_sum: the "m" sums of ``corrected_gradient_terms``, each
    (R,). Returns (R, d) Pa/m."""
    scale = gradient_scale(dim, ref)
    g = scale * dp_sum
    m = [scale * a for a in m_sum]
    if dim == 2:
        a, b, c = m
        det = a * c - b * b
        adj = ((c, -b), (-b, a))
    else:
        a, b, c, d, e, f = m  # xx xy xz yy yz zz
        adj = (
            (d * f - e * e, c * e - b * f, b * e - c * d),
            (c * e - b * f, a * f - c * c, b * c - a * e),
            (b * e - c * d, b * c - a * e, a * d - b * b),
        )
        det = a * adj[0][0] + b * adj[0][1] + c * adj[0][2]
    ok = det > CORRECTION_FLOOR
    inv_det = jnp.where(ok, 1.0 / jnp.where(ok, det, 1.0), 0.0)
    solved = jnp.stack(
        [sum(adj[r][k] * g[:, k] for k in range(dim)) * inv_det for r in range(dim)],
        axis=1,
    )
    return jnp.where(ok[:, None], solved, g)


def laplacian_term(pairs: Pairs, du: Vector, re: float) -> Vector:
    """(u_j - u_i) w(r) over ``pushes`` neighbours; summed and scaled by
    2d / (lambda0 n0), eq. (3). du: u_j - u_i, a ``Vector``."""
    mask = pairs.valid & pushes(pairs.tag_j)
    return scaled(jnp.where(mask, weight(pairs.r, re), 0.0), du)


def collision_term(
    pairs: Pairs, dv: Vector, distance: float, restitution: float
) -> Vector:
    """Velocity change of i from an inelastic collision (coefficient
    ``restitution``) along the line of centres with j, if the pair is closer
    than ``distance`` (m) and closing. dv: v_j - v_i, a ``Vector``. Fixed neighbours
    (walls, dummies) are infinitely heavy; other particles have equal masses.
    Summed over j (Jacobi); apply to moving particles only."""
    closing = -dot(dv, pairs.dx)  # |x_j - x_i| times the closing speed
    share = jnp.where(is_fixed(pairs.tag_j), 1.0, 0.5)
    mask = (
        pairs.valid
        & (pairs.r2 < distance * distance)
        & (closing > 0.0)
        & (pairs.tag_j != Tag.INACTIVE)
    )
    coef = jnp.where(mask, -(1.0 + restitution) * share * closing / pairs.r2, 0.0)
    return scaled(coef, pairs.dx)


def number_density(
    x: Array, idx: Array, tag: Array, re: float, safe_r: float, rows=None, dtype=None
) -> Array:
    """n_i = sum_j w(r_ij) (eq. 9 without rho0 / n0) of the first ``rows``
    rows of idx (all by default), in ``dtype`` (x's by default). Returns
    (rows,)."""
    rows = idx.shape[0] if rows is None else rows
    dtype = x.dtype if dtype is None else dtype
    return field_sum(
        lambda pr, _i, _j: density_term(pr, re),
        x,
        (),
        tag,
        idx,
        rows,
        jnp.zeros(rows, dtype),
        safe_r,
    )


def pressure_gradient(
    x: Array,
    idx: Array,
    tag: Array,
    p: Array,
    re: float,
    ref: Reference,
    safe_r: float,
    rows=None,
    corrected: bool = False,
) -> Array:
    """<grad P>_i = d/n0_grad sum_j (P_j + P_i) (x_j - x_i)/r^2 w_grad(r) (eq. 2)
    of the first ``rows`` rows of idx (all by default); ``corrected``: that of
    ``corrected_gradient`` instead. p: (N,) Pa. Returns (rows, d), Pa/m."""
    rows = idx.shape[0] if rows is None else rows
    if corrected:
        return _corrected_pressure_gradient(x, idx, tag, p, re, ref, safe_r, rows)
    total = field_sum(
        lambda pr, p_i, p_j: gradient_term(pr, p_i + p_j, re),
        x,
        p,
        tag,
        idx,
        rows,
        jnp.zeros((rows, x.shape[1]), p.dtype),
        safe_r,
    )
    return gradient_scale(x.shape[1], ref) * total


def _corrected_pressure_gradient(x, idx, tag, p, re, ref, safe_r, rows: int):
    """``corrected_gradient`` (Koshizuka & Oka's P_j - P_hat_i with the
    corrective matrix) of the first ``rows`` rows of idx: a pass for P_hat
    and one for the sums. p: (N,) Pa. Returns (rows, d), Pa/m."""
    dim = x.shape[1]
    p_hat = neighbourhood_minimum(x, idx, tag, p, re, rows, safe_r)
    fields = {"p": p, "p_hat": jnp.concatenate([p_hat, p[rows:]])}

    def term(pairs, own, nb):
        return corrected_gradient_terms(pairs, nb["p"] - own["p_hat"], re)

    entries = dim * (dim + 1) // 2
    init = {
        "dp": jnp.zeros((rows, dim), p.dtype),
        "m": tuple(jnp.zeros(rows, p.dtype) for _ in range(entries)),
    }
    sums = field_sum(term, x, fields, tag, idx, rows, init, safe_r)
    return corrected_gradient(sums["dp"], sums["m"], dim, ref)


def laplacian(
    x: Array, idx: Array, tag: Array, u: Array, re: float, ref: Reference, safe_r: float
) -> Array:
    """<lap u>_i = 2d/(lambda0 n0) sum_j (u_j - u_i) w(r_ij) (eq. 3). u: (N, d);
    ``ref`` computed with the same re.  Returns (N, d), (units of u)/m^2."""
    rows = idx.shape[0]
    total = field_sum(
        lambda pr, u_i, u_j: laplacian_term(pr, difference(u_j, u_i), re),
        x,
        u,
        tag,
        idx,
        rows,
        jnp.zeros_like(u[:rows]),
        safe_r,
    )
    return laplacian_scale(x.shape[1], ref) * total
