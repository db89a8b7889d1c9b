"""Particle interaction models of E-MPS: weights (4)(5), reference values (6)(7),
number density (9), pressure gradient (2), Laplacian (3) and the collision guard.

Radii ``re`` are in metres. Neighbour sums run over a dense (N, K) index array
``idx`` in jax-md's convention: ``idx[i, k] == N`` marks an empty slot. They
visit one column of ``idx`` at a time (``pair_sum``), so that no (N, K)
intermediate is ever stored: on CPU this runs several times faster than
gathering (N, K, d) blocks, because every pass streams through memory once.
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
    (fields (N, K) and (N, K, d)) or one column of the list ((N,), (N, d)).

    dx: x_j - x_i, m.  r: |x_j - x_i|, m, with a safe value (not 0) where
    ``valid`` is False.  valid: the slot holds a real pair.  j: neighbour
    index, clipped to N - 1 on empty slots.  tag_j: the neighbour's tag.
    """

    dx: Array
    r: Array
    valid: Array
    j: Array
    tag_j: Array

    def own(self, a: Array) -> Array:
        """A per-particle array (N, ...) taken at the pairs' rows (the first R
        particles) and broadcast against the pair axes."""
        rows = self.r.shape[0]
        a = a[:rows]
        return a.reshape(a.shape[:1] + (1,) * (self.r.ndim - 1) + a.shape[1:])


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


def pair_sum(x: Array, idx: Array, tag: Array, safe_r: float, term, init=None):
    """sum over neighbours of term(pairs), for idx (R, K): (R, ...) sums.

    ``term`` maps ``Pairs`` to a pytree of (N, K, ...) arrays; all its leaves
    are reduced over K in one fused pass. With ``init`` given, the sum instead
    visits one column at a time (``lax.fori_loop``, leaves shaped like init).
    """
    if init is None:
        pairs = pairs_of(x, idx, tag, safe_r)
        return jax.tree.map(lambda a: jnp.sum(a, axis=1), term(pairs))
    idx_t = idx.T

    def body(k, acc):
        pairs = pairs_of(x, idx_t[k], tag, safe_r)
        return jax.tree.map(jnp.add, acc, term(pairs))

    return lax.fori_loop(0, idx.shape[1], body, init)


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


def gradient_term(pairs: Pairs, p: Array, re: float) -> Array:
    """(P_j + P_i) (x_j - x_i) / r^2 w_grad(r) over ``pushes`` neighbours;
    summed and scaled by d / n0_grad, eq. (2). p: (N,) Pa."""
    mask = pairs.valid & pushes(pairs.tag_j)
    coef = jnp.where(
        mask,
        (p[pairs.j] + pairs.own(p)) * weight_gradient(pairs.r, re) / pairs.r**2,
        0.0,
    )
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


def number_density(x: Array, idx: Array, tag: Array, re: float, safe_r: float) -> Array:
    """n_i = sum_j w(r_ij) (eq. 9 without rho0 / n0). Returns (N,)."""
    return pair_sum(x, idx, tag, safe_r, lambda pr: density_term(pr, re))


def pressure_gradient(
    x: Array, idx: Array, tag: Array, p: Array, re: float, ref: Reference, safe_r: float
) -> Array:
    """<grad P>_i = d/n0_grad sum_j (P_j + P_i) (x_j - x_i)/r^2 w_grad(r) (eq. 2).
    p: (N,) Pa.  Returns (N, d), Pa/m."""
    dim = x.shape[1]
    total = pair_sum(
        x,
        idx,
        tag,
        safe_r,
        lambda pr: gradient_term(pr, p, re),
        jnp.zeros_like(x[: idx.shape[0]]),
    )
    return (dim / ref.n0_grad) * total


def laplacian(
    x: Array, idx: Array, tag: Array, u: Array, re: float, ref: Reference, safe_r: float
) -> Array:
    """<lap u>_i = 2d/(lambda0 n0) sum_j (u_j - u_i) w(r_ij) (eq. 3). u: (N, d);
    ``ref`` computed with the same re.  Returns (N, d), (units of u)/m^2."""
    dim = x.shape[1]

    def term(pr):
        return laplacian_term(pr, u[pr.j] - pr.own(u), re)

    return (2.0 * dim / (ref.lambda0 * ref.n0)) * pair_sum(
        x, idx, tag, safe_r, term, jnp.zeros_like(u[: idx.shape[0]])
    )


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

    def term(pr):
        return collision_term(pr, v[pr.j] - pr.own(v), distance, restitution)

    return pair_sum(x, idx, tag, safe_r, term)
