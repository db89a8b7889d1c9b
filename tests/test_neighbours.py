import jax.numpy as jnp
import numpy as np
from scipy.spatial import cKDTree

from emps_jax.neighbours import Neighbours, overflowed


def pairs_of(idx, n):
    idx = np.asarray(idx)
    return {(i, int(j)) for i in range(n) for j in idx[i] if j < n}


def test_list_matches_brute_force_and_rebuild():
    rng = np.random.default_rng(1)
    x = rng.random((400, 2)) * [2.0, 1.0] - [0.5, 0.2]
    nb = Neighbours(
        cutoff=0.1,
        skin=0.02,
        origin=np.array([-0.6, -0.3]),
        box=np.array([2.2, 1.2]),
        capacity_multiplier=1.3,
    )
    nbr = nb.allocate(jnp.asarray(x))
    truth = {(i, j) for i, j in cKDTree(x).query_pairs(0.1)}
    truth |= {(j, i) for i, j in truth}
    listed = pairs_of(nbr.idx, len(x))
    assert truth <= listed  # every pair within the cutoff is listed
    d = np.array([np.linalg.norm(x[i] - x[j]) for i, j in listed])
    assert d.max() < 0.12 + 1e-12  # nothing beyond cutoff + skin
    # a displacement under skin/2 keeps the list; a larger one rebuilds it
    same = nb.update(jnp.asarray(x + 0.006), nbr)
    assert np.array_equal(same.idx, nbr.idx)
    moved = nb.update(jnp.asarray(x + 0.02), nbr)
    np.testing.assert_allclose(moved.reference_position, x + 0.02 + [0.6, 0.3])
    forced = nb.rebuild(jnp.asarray(x), nbr)
    assert pairs_of(forced.idx, len(x)) == listed
    assert not overflowed(forced)


def test_overflow_is_reported():
    x = np.stack(np.meshgrid(np.arange(10.0), np.arange(10.0)), -1).reshape(-1, 2)
    nb = Neighbours(
        cutoff=1.5,
        skin=0.2,
        origin=np.array([-5.0, -5.0]),
        box=np.array([20.0, 20.0]),
        capacity_multiplier=1.0,
    )
    nbr = nb.allocate(jnp.asarray(x))
    squeezed = nb.rebuild(jnp.asarray(x * 0.5), nbr)  # twice as many neighbours
    assert overflowed(squeezed)
