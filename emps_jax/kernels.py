"""Particle interaction models of E-MPS: weights (4)(5), reference values (6)(7),
number density (9), pressure gradient (2), Laplacian (3) and the collision guard.

Radii ``re`` are in metres. Neighbour sums run over a dense (N, K) index array
``idx`` in jax-md's convention: ``idx[i, k] == N`` marks an empty slot.
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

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
    """Pair geometry of every particle with its listed neighbours.

    dx: (N, K, d) x_j - x_i, m.  r: (N, K) |x_j - x_i|, m, with a safe value
    (not 0) where ``valid`` is False.  valid: (N, K) slot holds a real pair.
    j: (N, K) neighbour index, clipped to N - 1 on empty slots.
    tag_j: (N, K) the neighbour's tag (gathered once, masks derive from it).
    """

    dx: Array
    r: Array
    valid: Array
    j: Array
    tag_j: Array


def pair_geometry(x: Array, idx: Array, tag: Array, safe_r: float) -> Pairs:
    """Distances from each particle to its neighbours. x: (N, d); idx: (N, K);
    tag: (N,) int8.

    Empty slots and coincident particles get r = safe_r, so that 1/r stays
    finite in the forward pass and in gradients (guard before dividing).
    """
    n = x.shape[0]
    j = jnp.minimum(idx, n - 1)
    dx = x[j] - x[:, None, :]
    r2 = jnp.sum(dx * dx, axis=-1)
    valid = (idx < n) & (r2 > 0.0)
    r = jnp.sqrt(jnp.where(valid, r2, safe_r * safe_r))
    return Pairs(dx=dx, r=r, valid=valid, j=j, tag_j=tag[j])


def number_density(pairs: Pairs, re: float) -> Array:
    """n_i = sum_j w(r_ij) (eq. 9 without the rho0/n0 factor), over every
    neighbour but inactive padding. Returns (N,)."""
    mask = pairs.valid & (pairs.tag_j != Tag.INACTIVE)
    return jnp.sum(jnp.where(mask, weight(pairs.r, re), 0.0), axis=1)


def pushes(tag: Array) -> Array:
    """Particles that take part in the gradient and Laplacian sums: fluid,
    walls and bodies (not dummies, not padding)."""
    return (tag == Tag.FLUID) | (tag == Tag.WALL) | (tag == Tag.RIGID)


def is_fixed(tag: Array) -> Array:
    """Particles that never move: walls and dummies."""
    return (tag == Tag.WALL) | (tag == Tag.DUMMY)


def pressure_gradient(
    pairs: Pairs, p: Array, re: float, ref: Reference, dim: int
) -> Array:
    """<grad P>_i = d/n0_grad sum_j (P_j + P_i) (x_j - x_i)/r^2 w_grad(r) (eq. 2).

    p: (N,) Pa.  Sums over ``pushes`` neighbours.  Returns (N, d), Pa/m.
    """
    mask = pairs.valid & pushes(pairs.tag_j)
    coef = jnp.where(
        mask, (p[pairs.j] + p[:, None]) * weight_gradient(pairs.r, re) / pairs.r**2, 0.0
    )
    return (dim / ref.n0_grad) * jnp.sum(coef[..., None] * pairs.dx, axis=1)


def laplacian(pairs: Pairs, du: Array, re: float, ref: Reference, dim: int) -> Array:
    """<lap u>_i = 2d/(lambda0 n0) sum_j (u_j - u_i) w(r_ij) (eq. 3).

    du: (N, K, d) u_j - u_i.  Sums over ``pushes`` neighbours.  ``ref`` must be
    computed with the same re.  Returns (N, d), (units of u)/m^2.
    """
    mask = pairs.valid & pushes(pairs.tag_j)
    w = jnp.where(mask, weight(pairs.r, re), 0.0)
    return (2.0 * dim / (ref.lambda0 * ref.n0)) * jnp.sum(w[..., None] * du, axis=1)


def collision_impulse(
    pairs: Pairs, dv: Array, moves: Array, distance: float, restitution: float
) -> Array:
    """Velocity change that stops pairs closer than ``distance`` (m) from
    closing further: an inelastic collision with coefficient ``restitution``
    along the line of centres, summed over all such pairs (Jacobi).

    dv: (N, K, d) v_j - v_i.  moves: (N,) bool, particles whose velocity may
    change.  Fixed neighbours (walls, dummies) are infinitely heavy; all other
    particles have equal masses.  Returns (N, d), m/s.
    """
    e = pairs.dx / pairs.r[..., None]
    closing = -jnp.sum(dv * e, axis=-1)
    solid = is_fixed(pairs.tag_j)
    share = jnp.where(solid, 1.0, 0.5)
    mask = (
        pairs.valid
        & (pairs.r < distance)
        & (closing > 0.0)
        & (pairs.tag_j != Tag.INACTIVE)
    )
    coef = jnp.where(mask, -(1.0 + restitution) * share * closing, 0.0)
    impulse = jnp.sum(coef[..., None] * e, axis=1)
    return jnp.where(moves[:, None], impulse, 0.0)
