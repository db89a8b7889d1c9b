"""Particle interaction models of E-MPS: weights (4)(5), reference values (6)(7),
number density (9), pressure gradient (2), Laplacian (3) and the collision guard.

Radii ``re`` are in metres. Neighbour sums run over a dense (N, K) index array
``idx`` in jax-md's convention: ``idx[i, k] == N`` marks an empty slot. They
visit the columns of ``idx`` in blocks (``field_sum``): all at once (one
fused pass, the fastest on CPU for 2D lists about 30 wide, forward and
reverse), a few at a time (blocks of 8 for 3D lists about 100 wide), or one
at a time (no (N, K) intermediate at all).
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array, lax

from .state import Tag


def weight_gradient(r, re):
    """w_grad(r) = re/r - r/re for r < re, else 0 (eq. 4). r > 0."""
    return jnp.where(r < re, re / r - r / re, 0.0)


def weight(r, re):
    """w(r) = re/r + r/re - 2 for r < re, else 0 (eq. 5). r > 0."""
    return jnp.where(r < re, re / r + r / re - 2.0, 0.0)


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
    reach = math.ceil(re / l0)
    n0 = n0_grad = r2w = 0.0
    for offset in itertools.product(range(-reach, reach + 1), repeat=dim):
        if not any(offset):
            continue
        r = l0 * math.sqrt(sum(k * k for k in offset))
        if r >= re:
            continue
        w = re / r + r / re - 2.0
        n0 += w
        n0_grad += re / r - r / re
        r2w += r * r * w
    return Reference(n0=n0, n0_grad=n0_grad, lambda0=r2w / n0)


class Pairs(NamedTuple):
    """Geometry of each particle with its listed neighbours: all of them
    (fields (R, K) and (R, K, d)) or a block of b columns ((R, b), (R, b, d)).

    dx: x_j - x_i, m.  r: |x_j - x_i|, m, with a safe value (not 0) where
    ``valid`` is False.  valid: the slot holds a real pair.  j: neighbour
    index, clipped to N - 1 on empty slots.  tag_j: the neighbour's tag.
    """

    dx: Array
    r: Array
    valid: Array
    j: Array
    tag_j: Array


def pairs_of(x: Array, idx: Array, tag: Array, safe_r: float) -> Pairs:
    """Pairs of the first R particles with their neighbours in idx, (R, K) or
    one column (R,) (N marks an empty slot), R <= N: the rows of the list that
    a pass needs (particles are ordered fluid, rigid, wall, dummy, so the
    moving ones and those with pressure are leading rows). x: (N, d); tag: (N,).

    Empty slots and coincident particles get r = safe_r, so that 1/r stays
    finite in the forward pass and in gradients (guard before dividing).
    """
    n, rows = x.shape[0], idx.shape[0]
    j = jnp.minimum(idx, n - 1)
    own = x[:rows]
    dx = x[j] - own.reshape(own.shape[:1] + (1,) * (idx.ndim - 1) + own.shape[1:])
    r2 = jnp.sum(dx * dx, axis=-1)
    valid = (idx < n) & (r2 > 0.0)
    r = jnp.sqrt(jnp.where(valid, r2, safe_r * safe_r))
    return Pairs(dx=dx, r=r, valid=valid, j=j, tag_j=tag[j])


def _column(x, fields, tag, idx_col, rows: int, safe_r: float):
    """Pairs of the first ``rows`` particles with the neighbours in a block of
    columns (rows, b) of the list, and the fields at both ends:
    (pairs, own (rows, 1, ...), nb (rows, b, ...))."""
    pairs = pairs_of(x, idx_col, tag, safe_r)
    own = jax.tree.map(lambda a: _expand(a[:rows]), fields)
    nb = jax.tree.map(lambda a: a[pairs.j], fields)
    return pairs, own, nb


def _expand(a):
    """(R, ...) -> (R, 1, ...): a row's value against its block of pairs."""
    return a.reshape(a.shape[:1] + (1,) + a.shape[1:])


def _blocks(idx, block: int):
    """(R, K) -> (ceil(K / b), R, b): the list's columns in blocks of b,
    padded with empty slots (the largest index + 1 marks one, as N does)."""
    r, k = idx.shape
    nb = -(-k // block)
    pad = jnp.full((r, nb * block - k), jnp.iinfo(idx.dtype).max, idx.dtype)
    return jnp.concatenate([idx, pad], axis=1).reshape(r, nb, block).transpose(1, 0, 2)


def field_sum(term, x, fields, tag, idx, rows: int, init, safe_r: float, block=1):
    """sum over neighbours of term(pairs, f_i, f_j) for the first ``rows`` rows
    of idx; returns a pytree shaped like ``init`` (rows, ...).

    fields: a pytree of per-particle arrays (N, ...) (velocities, pressures)
    that ``term`` sees at the pair's own end (f_i, (rows, 1, ...)) and at its
    neighbours (f_j, (rows, b, ...)); x: (N, d); idx: (R_list, K), R_list >= rows.

    block: list columns visited at once (``lax.fori_loop`` over blocks of b
    columns; b >= K, e.g. ``FUSED``: one fused pass over the whole list).
    On CPU one fused pass is the fastest for 2D lists (about 30 wide) from
    2 000 to 90 000 particles, forward and reverse; for 3D lists (about 100
    wide) blocks of 8 are (``experiments/bench/blocks.py``).
    """
    k = idx.shape[1]
    if block >= k:
        out = term(*_column(x, fields, tag, idx[:rows], rows, safe_r))
        return jax.tree.map(lambda a, o: a + jnp.sum(o, axis=1), init, out)
    idx_b = _blocks(idx[:rows], block)

    def body(i, acc):
        out = term(*_column(x, fields, tag, idx_b[i], rows, safe_r))
        return jax.tree.map(lambda a, o: a + jnp.sum(o, axis=1), acc, out)

    return lax.fori_loop(0, idx_b.shape[0], body, init)


def pushes(tag: Array) -> Array:
    """Particles that take part in the gradient and Laplacian sums: fluid,
    walls and bodies (not dummies, not padding)."""
    return (tag == Tag.FLUID) | (tag == Tag.WALL) | (tag == Tag.RIGID)


def is_fixed(tag: Array) -> Array:
    """Particles that never move: walls and dummies."""
    return (tag == Tag.WALL) | (tag == Tag.DUMMY)


def density_term(pairs: Pairs, re: float) -> Array:
    """w(r_ij) over every neighbour but padding; summed, eq. (9)'s n_i."""
    return jnp.where(
        pairs.valid & (pairs.tag_j != Tag.INACTIVE), weight(pairs.r, re), 0.0
    )


def gradient_term(pairs: Pairs, p_sum: Array, re: float) -> Array:
    """(P_j + P_i) (x_j - x_i) / r^2 w_grad(r) over ``pushes`` neighbours;
    summed and scaled by d / n0_grad, eq. (2). p_sum: P_i + P_j of each pair,
    Pa, shaped like pairs.r."""
    mask = pairs.valid & pushes(pairs.tag_j)
    coef = jnp.where(mask, p_sum * weight_gradient(pairs.r, re) / pairs.r**2, 0.0)
    return coef[..., None] * pairs.dx


def laplacian_term(pairs: Pairs, du: Array, re: float) -> Array:
    """(u_j - u_i) w(r) over ``pushes`` neighbours; summed and scaled by
    2d / (lambda0 n0), eq. (3). du: (N, d)."""
    mask = pairs.valid & pushes(pairs.tag_j)
    return jnp.where(mask, weight(pairs.r, re), 0.0)[..., None] * du


def collision_term(
    pairs: Pairs, dv: Array, distance: float, restitution: float
) -> Array:
    """Velocity change of i from an inelastic collision (coefficient
    ``restitution``) along the line of centres with j, if the pair is closer
    than ``distance`` (m) and closing. dv: (N, d) v_j - v_i. Fixed neighbours
    (walls, dummies) are infinitely heavy; other particles have equal masses.
    Summed over j (Jacobi); apply to moving particles only."""
    closing = -jnp.sum(dv * pairs.dx, axis=-1)  # |x_j - x_i| times the closing speed
    share = jnp.where(is_fixed(pairs.tag_j), 1.0, 0.5)
    mask = (
        pairs.valid
        & (pairs.r < distance)
        & (closing > 0.0)
        & (pairs.tag_j != Tag.INACTIVE)
    )
    coef = jnp.where(mask, -(1.0 + restitution) * share * closing / pairs.r**2, 0.0)
    return coef[..., None] * pairs.dx


FUSED = 1 << 30  # a block wider than any list: one fused pass (``field_sum``)


def number_density(
    x: Array,
    idx: Array,
    tag: Array,
    re: float,
    safe_r: float,
    rows: int | None = None,
    block: int = FUSED,
) -> Array:
    """n_i = sum_j w(r_ij) (eq. 9 without rho0 / n0) of the first ``rows``
    rows of idx (all by default). Returns (rows,). block: ``field_sum``."""
    rows = idx.shape[0] if rows is None else rows
    return field_sum(
        lambda pr, _i, _j: density_term(pr, re),
        x,
        (),
        tag,
        idx,
        rows,
        jnp.zeros(rows, x.dtype),
        safe_r,
        block,
    )


def pressure_gradient(
    x: Array,
    idx: Array,
    tag: Array,
    p: Array,
    re: float,
    ref: Reference,
    safe_r: float,
    rows: int | None = None,
    block: int = 1,
) -> Array:
    """<grad P>_i = d/n0_grad sum_j (P_j + P_i) (x_j - x_i)/r^2 w_grad(r) (eq. 2)
    of the first ``rows`` rows of idx (all by default). p: (N,) Pa.
    Returns (rows, d), Pa/m. block: ``field_sum``."""
    dim = x.shape[1]
    rows = idx.shape[0] if rows is None else rows
    total = field_sum(
        lambda pr, p_i, p_j: gradient_term(pr, p_i + p_j, re),
        x,
        p,
        tag,
        idx,
        rows,
        jnp.zeros_like(x[:rows]),
        safe_r,
        block,
    )
    return (dim / ref.n0_grad) * total


def laplacian(
    x: Array, idx: Array, tag: Array, u: Array, re: float, ref: Reference, safe_r: float
) -> Array:
    """<lap u>_i = 2d/(lambda0 n0) sum_j (u_j - u_i) w(r_ij) (eq. 3). u: (N, d);
    ``ref`` computed with the same re.  Returns (N, d), (units of u)/m^2."""
    dim = x.shape[1]
    rows = idx.shape[0]
    total = field_sum(
        lambda pr, u_i, u_j: laplacian_term(pr, u_j - u_i, re),
        x,
        u,
        tag,
        idx,
        rows,
        jnp.zeros_like(u[:rows]),
        safe_r,
    )
    return (2.0 * dim / (ref.lambda0 * ref.n0)) * total


def collision_impulse(
    x: Array,
    idx: Array,
    tag: Array,
    v: Array,
    distance: float,
    restitution: float,
    safe_r: float,
) -> Array:
    """Summed ``collision_term`` of every particle, (N, d) m/s (unmasked)."""

    def term(pr, v_i, v_j):
        return collision_term(pr, v_j - v_i, distance, restitution)

    rows = idx.shape[0]
    return field_sum(
        term, x, v, tag, idx, rows, jnp.zeros_like(v[:rows]), safe_r, FUSED
    )
