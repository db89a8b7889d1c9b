import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
from jax_md.partition import PartitionErrorCode
from scipy.spatial import cKDTree

from emps_jax.neighbours import Neighbours, overflowed


def pairs_of(idx, n, rows=None):
    idx = np.asarray(idx)
    rows = n if rows is None else rows
    return {(i, int(j)) for i in range(rows) for j in idx[i] if j < n}


@pytest.mark.parametrize("builder", ["strips", "jax-md"])
def test_list_matches_brute_force_and_rebuild(builder):
    rng = np.random.default_rng(1)
    x = rng.random((400, 2)) * [2.0, 1.0] - [0.5, 0.2]
    nb = Neighbours(
        cutoff=0.1,
        skin=0.02,
        origin=np.array([-0.6, -0.3]),
        box=np.array([2.2, 1.2]),
        capacity_multiplier=1.3,
        builder=builder,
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


@pytest.mark.parametrize("dim", [2, 3])
def test_strips_give_jax_md_pairs_on_their_rows(dim):
    """The strip builder lists exactly jax-md's pairs for the first ``rows``
    particles (clustered, as after an impact) and leaves the others empty."""
    rng = np.random.default_rng(dim)
    n = 3000 if dim == 2 else 4000
    x = rng.normal(size=(n, dim)) * 0.15 + 0.5
    x = np.clip(x, 0.01, 0.99)
    strips = Neighbours(
        cutoff=0.03 if dim == 2 else 0.06,
        skin=0.006,
        origin=np.zeros(dim),
        box=np.ones(dim),
        capacity_multiplier=1.2,
        rows=n // 2,
    )
    ref = dataclasses.replace(strips, builder="jax-md")
    a = strips.allocate(jnp.asarray(x))
    b = ref.allocate(jnp.asarray(x))
    assert not overflowed(a) and a.idx.shape[1] > 10
    if dim == 2:  # strips longer than one 32-bit mask word (``_near_words``)
        assert a.cell_list_capacity > 32
    assert pairs_of(a.idx, n, n // 2) == pairs_of(b.idx, n, n // 2)
    assert np.all(np.asarray(a.idx)[n // 2 :] == n)
    shifted = jnp.asarray(x + 0.004)  # a rebuild inside jit gives the same too
    rebuilt = strips.rebuild(shifted, a)  # written over the old list's buffer
    assert pairs_of(rebuilt.idx, n, n // 2) == pairs_of(
        ref.rebuild(shifted, b).idx, n, n // 2
    )
    assert np.all(np.asarray(rebuilt.idx)[n // 2 :] == n)
    # no entry of the old list survives: every row gets a new neighbourhood
    swapped = jnp.asarray(x[::-1].copy())
    again = strips.rebuild(swapped, a)
    assert pairs_of(again.idx, n, n // 2) == pairs_of(
        ref.rebuild(swapped, b).idx, n, n // 2
    )


def unit_lattice_list(builder="strips"):
    """A 10 x 10 unit lattice and a list of spacing-1.5 reach, tight rows."""
    x = np.stack(np.meshgrid(np.arange(10.0), np.arange(10.0)), -1).reshape(-1, 2)
    nb = Neighbours(
        cutoff=1.5,
        skin=0.2,
        origin=np.array([-5.0, -5.0]),
        box=np.array([20.0, 20.0]),
        capacity_multiplier=1.0,
        builder=builder,
    )
    return x, nb


@pytest.mark.parametrize("builder", ["strips", "jax-md"])
def test_overflow_is_reported(builder):
    x, nb = unit_lattice_list(builder)
    nbr = nb.allocate(jnp.asarray(x))
    squeezed = nb.rebuild(jnp.asarray(x * 0.5), nbr)  # twice as many neighbours
    assert overflowed(squeezed)


def test_strip_capacity_overflow_is_reported():
    """Particles crowding into one strip past its capacity raise the strip
    flag (a pair would otherwise be missed), which ``overflowed`` reads."""
    x, nb = unit_lattice_list()
    nbr = nb.allocate(jnp.asarray(x), extra_capacity=40)  # wide rows
    crowded = jnp.asarray(x * 0.05)  # all 100 particles into one cell
    code = int(nb.rebuild(crowded, nbr).error.code)
    assert code & int(PartitionErrorCode.CELL_LIST_OVERFLOW)
