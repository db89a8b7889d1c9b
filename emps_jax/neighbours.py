"""The one module that talks to jax-md: a dense Verlet neighbour list.

The list holds every pair closer than ``cutoff + skin``; it is rebuilt (inside
jit, by jax-md's ``update``) only when some particle has moved more than
``skin / 2`` since the last build. Positions are shifted by ``origin`` so that
jax-md sees them in [0, box).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
from jax import Array
from jax_md import partition, space

NeighborList = partition.NeighborList


@dataclasses.dataclass(frozen=True)
class Neighbours:
    """Static description of the search. cutoff, skin: m.  origin, box: (d,) m."""

    cutoff: float
    skin: float
    origin: np.ndarray
    box: np.ndarray
    capacity_multiplier: float

    def __post_init__(self):
        displacement, _ = space.free()
        r_list = self.cutoff + self.skin
        # jax-md drops its cell list (O(N^2) search) when a side is under
        # 3 cells; pad the box, harmless in free space (jax-md #195).
        box = np.maximum(np.asarray(self.box, float), 3.05 * r_list)
        fns = partition.neighbor_list(
            displacement,
            jnp.asarray(box),
            r_cutoff=self.cutoff,
            dr_threshold=self.skin,
            capacity_multiplier=self.capacity_multiplier,
            format=partition.Dense,
        )
        object.__setattr__(self, "_fns", fns)

    def _local(self, x: Array) -> Array:
        return x - jnp.asarray(self.origin, dtype=x.dtype)

    def allocate(self, x: Array, extra_capacity: int = 0) -> NeighborList:
        """Build a list sized for positions x (N, d) (host side, not jittable)."""
        return self._fns.allocate(self._local(x), extra_capacity=extra_capacity)

    def update(self, x: Array, nbr: NeighborList) -> NeighborList:
        """Rebuild within the allocated capacity if anything moved > skin/2."""
        return nbr.update(self._local(x))

    def moved2(self, x: Array, nbr: NeighborList) -> Array:
        """(N,) squared displacement since the list was built, m^2."""
        return jnp.sum((self._local(x) - nbr.reference_position) ** 2, axis=1)

    def rebuild(self, x: Array, nbr: NeighborList) -> NeighborList:
        """Rebuild now, whatever the displacement (keeps the capacity)."""
        far = jnp.full_like(nbr.reference_position, jnp.inf)
        return nbr.set(reference_position=far).update(self._local(x))


def overflowed(nbr: NeighborList) -> bool:
    """True if a rebuild since allocation ran out of room (host side)."""
    return bool(nbr.did_buffer_overflow)
