"""Perfect lattices and brute-force neighbour lists for the operator tests."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from scipy.spatial import cKDTree


def lattice(dim, n, l0):
    """(n^dim, d) sites of a square (2D) or cubic (3D) lattice of spacing l0."""
    axes = [np.arange(n) * l0] * dim
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim)


def brute_idx(x, cutoff):
    """Dense (N, K) neighbour indices by KD-tree, padded with N."""
    lists = cKDTree(x).query_ball_point(x, cutoff)
    k = max(len(s) for s in lists)
    idx = np.full((len(x), k), len(x), np.int32)
    for i, s in enumerate(lists):
        s = [j for j in s if j != i]
        idx[i, : len(s)] = s
    return jnp.asarray(idx)
