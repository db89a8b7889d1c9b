"""Reverse mode of the three pair sums without scatters (``Static.pair_adjoint``).

The transpose of a gathered neighbour value x_j is a scatter-add into
particle j, and on CPU one scatter-add of a value per listed pair costs more
than a whole forward pass (``experiments/design/pair_adjoint.py``); autodiff
puts one in the backward for every coordinate and field a pass gathers.
On a symmetric list (j is in i's list when i is in j's, as a list built to
a distance is, once it holds a row for every particle) the cotangent of
particle a can instead be summed over a's own list, from the terms of both
directions of each of its pairs (a, b) and (b, a), in one pass of gathers.

With g the cotangent of a pass's output, m_ab the pair's mask as row a sees
it (pushes or is listed by b), m_ba as row b sees it, dx = x_b - x_a,
r = |dx| and u = m_ba g_b - m_ab g_a (g zero past the rows the pass made):

* number density (9), n_a = sum_b m_ab w(r):
  x_a-bar = -sum_b (w'(r) / r) dx (m_ab g_a + m_ba g_b);
* pressure gradient (2) unscaled, G_a = sum_b m_ab (P_a + P_b) phi(r) dx with
  phi = w_grad / r^2: x_a-bar = sum_b (P_a + P_b) [phi u + (phi' / r)
  (u . dx) dx], P_a-bar = -sum_b phi (u . dx);
* Laplacian (3) unscaled, L_a = sum_b m_ab w(r) (v_b - v_a):
  v_a-bar = sum_b w u, x_a-bar = sum_b (w' / r) (u . dv) dx, dv = v_b - v_a.

The forward passes are those of ``kernels`` (the same numbers). These are
``jax.custom_vjp`` functions, so forward mode (``jax.jvp``) through them is
not defined: the setting is for reverse-mode rollouts (``design.Setup``'s
``adjoint = "gather"``). They need a list row for every particle
(otherwise particles past the list would miss their cotangents) and hold
for the paper scheme's passes only (no collision guard, no corrected
gradient, no carried density); ``check`` refuses the rest by name.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from . import kernels
from .kernels import Pairs, dot, pushes
from .state import Tag


def check(static) -> None:
    """Refuse ``Static.pair_adjoint`` where these adjoints do not hold."""
    for flag, name in (
        (static.collision, "the collision guard (numerics.collision_distance = 0)"),
        (
            static.corrected_gradient,
            'the corrected gradient (numerics.gradient = "paper")',
        ),
        (static.continuity, 'the stabilised scheme (numerics.scheme = "paper")'),
    ):
        if flag:
            raise ValueError(
                f"the gathering adjoint of the pair sums does not cover {name}: "
                "switch it off or use adjoint = 'autodiff'"
            )


def _all_rows(x, idx):
    if idx.shape[0] != x.shape[0]:
        raise ValueError(
            f"the gathering adjoint needs a list row for every particle: the list "
            f"has {idx.shape[0]} rows for {x.shape[0]} particles (a scene whose "
            "passes skip rows); use adjoint = 'autodiff'"
        )


def _masks(pairs: Pairs, tag, own):
    """(m_ab, m_ba): the pair's mask from row a's side and from b's, given
    ``own(tag_b)`` the mask a pass applies to a neighbour's tag."""
    r_list = pairs.r.shape[0]
    return pairs.valid & own(pairs.tag_j), pairs.valid & own(tag[:r_list, None])


def _listed(tag_j):
    return tag_j != Tag.INACTIVE


def _slope_of_weight_gradient_over_r2(r, re):
    """(phi, phi') with phi = w_grad(r) / r^2 (eq. 4, ``kernels.weight_gradient``)
    and its slope -3 re / r^4 + 1 / (re r^2)."""
    phi = kernels.weight_gradient(r, re) / r**2
    slope = jnp.where(r < re, -3.0 * re / r**4 + 1.0 / (re * r * r), 0.0)
    return phi, slope


# --- number density (9) ----------------------------------------------------


@functools.partial(jax.custom_vjp, nondiff_argnums=(3, 4, 5))
def density_sum(x, idx, tag, re: float, safe_r: float, rows: int):
    """``kernels.number_density`` of the first ``rows`` rows, (rows,)."""
    return kernels.number_density(x, idx, tag, re, safe_r, rows)


def _density_fwd(x, idx, tag, re, safe_r, rows):
    _all_rows(x, idx)
    return density_sum(x, idx, tag, re, safe_r, rows), (x, idx, tag)


def _density_bwd(re, safe_r, rows, res, g):
    x, idx, tag = res
    pairs = kernels.pairs_of(x, idx, tag, safe_r)
    g = kernels.pad_rows(g, x.shape[0])
    m_ab, m_ba = _masks(pairs, tag, _listed)
    both = jnp.where(m_ab, g[:, None], 0.0) + jnp.where(m_ba, g[pairs.j], 0.0)
    coef = -kernels.weight_slope(pairs.r, re) / pairs.r * both
    xs = kernels.sum_pairs(tuple(coef * d for d in pairs.dx))
    return jnp.stack(xs, axis=1), None, None


density_sum.defvjp(_density_fwd, _density_bwd)


# --- pressure gradient (2) ---------------------------------------------------


@functools.partial(jax.custom_vjp, nondiff_argnums=(4, 5, 6))
def gradient_sum(x, idx, tag, p, re: float, safe_r: float, rows: int):
    """The sum of (2) (``kernels.gradient_term``, unscaled) of the first
    ``rows`` rows, (rows, d)."""

    def term(pr, p_i, p_j):
        return kernels.gradient_term(pr, p_i + p_j, re)

    return _vector_sum(term, x, p, tag, idx, rows, safe_r)


def _vector_sum(term, x, field, tag, idx, rows, safe_r):
    """``kernels.field_sum`` of a term whose sums are vectors, (rows, d)."""
    return kernels.field_sum(
        term, x, field, tag, idx, rows, jnp.zeros_like(x[:rows]), safe_r
    )


def _gradient_fwd(x, idx, tag, p, re, safe_r, rows):
    _all_rows(x, idx)
    return gradient_sum(x, idx, tag, p, re, safe_r, rows), (x, idx, tag, p)


def _cross(pairs: Pairs, g, m_ab, m_ba):
    """u = m_ba g_b - m_ab g_a, a ``Vector`` of pairs; g (N, d)."""
    return tuple(
        jnp.where(m_ba, c[pairs.j], 0.0) - jnp.where(m_ab, c[:, None], 0.0)
        for c in kernels.components(g)
    )


def _gradient_bwd(re, safe_r, rows, res, g):
    x, idx, tag, p = res
    pairs = kernels.pairs_of(x, idx, tag, safe_r)
    m_ab, m_ba = _masks(pairs, tag, pushes)
    u = _cross(pairs, kernels.pad_rows(g, x.shape[0]), m_ab, m_ba)
    phi, slope = _slope_of_weight_gradient_over_r2(pairs.r, re)
    s = p[:, None] + p[pairs.j]
    ud = dot(u, pairs.dx)
    k1, k2 = s * phi, s * slope / pairs.r * ud
    xs = tuple(k1 * uc + k2 * dc for uc, dc in zip(u, pairs.dx, strict=True))
    sums = kernels.sum_pairs((*xs, -phi * ud))
    return jnp.stack(sums[:-1], axis=1), None, None, sums[-1]


gradient_sum.defvjp(_gradient_fwd, _gradient_bwd)


# --- Laplacian (3) -------------------------------------------------------


@functools.partial(jax.custom_vjp, nondiff_argnums=(4, 5, 6))
def laplacian_sum(x, idx, tag, v, re: float, safe_r: float, rows: int):
    """The sum of (3) (``kernels.laplacian_term``, unscaled) of the first
    ``rows`` rows, (rows, d)."""

    def term(pr, v_i, v_j):
        return kernels.laplacian_term(pr, kernels.difference(v_j, v_i), re)

    return _vector_sum(term, x, v, tag, idx, rows, safe_r)


def _laplacian_fwd(x, idx, tag, v, re, safe_r, rows):
    _all_rows(x, idx)
    return laplacian_sum(x, idx, tag, v, re, safe_r, rows), (x, idx, tag, v)


def _laplacian_bwd(re, safe_r, rows, res, g):
    x, idx, tag, v = res
    pairs = kernels.pairs_of(x, idx, tag, safe_r)
    m_ab, m_ba = _masks(pairs, tag, pushes)
    u = _cross(pairs, kernels.pad_rows(g, x.shape[0]), m_ab, m_ba)
    vc = kernels.components(v)
    dv = tuple(c[pairs.j] - c[:, None] for c in vc)
    w = kernels.weight(pairs.r, re)
    coef = kernels.weight_slope(pairs.r, re) / pairs.r * dot(u, dv)
    xs = tuple(coef * d for d in pairs.dx)
    vs = tuple(w * uc for uc in u)
    sums = kernels.sum_pairs((*xs, *vs))
    d = x.shape[1]
    return jnp.stack(sums[:d], axis=1), None, None, jnp.stack(sums[d:], axis=1)


laplacian_sum.defvjp(_laplacian_fwd, _laplacian_bwd)
