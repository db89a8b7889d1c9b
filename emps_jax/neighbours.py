"""Dense Verlet neighbour lists in jax-md's format, and their two builders.

The list (a jax-md ``NeighborList``, ``Dense`` format: ``idx`` (N, K), N marks
an empty slot) holds every pair closer than ``cutoff + skin``; it is rebuilt
inside jit only when some particle has moved more than ``skin / 2`` since the
last build. Two builders fill it:

* ``"strips"`` (default): particles are sorted by cell (cells of side
  (cutoff + skin) / 2, x fastest); the cells a particle's neighbours can lie in
  form 5 (2D) or 25 (3D) runs of 5 consecutive cells along x, each a contiguous
  range of the sorted order, so candidates are read straight from the sort
  without a padded per-cell table; each row's near candidates are packed
  into bit masks and the list filled from their set bits, one column at a
  time (``_build``). Only the first ``rows`` particles get a row
  (the moving ones and the walls; dummy walls need no sums of their own), the
  others an empty one.
* ``"jax-md"``: jax-md's cell list over every row (the reference; 2-3 times
  slower to rebuild at 100 k particles on CPU, ``experiments/bench/profile.py``,
  but it compiles about a second faster, so ``builder_for("auto", N)`` picks it
  for small scenes).

Both give the same pairs on the rows that have them (``tests/test_neighbours``).
Positions are shifted by ``origin`` so that the search sees them in [0, box).
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax
from jax_md import partition, space

NeighborList = partition.NeighborList
_PEC = partition.PartitionErrorCode
# cells per list reach. 3 rebuilds a lattice at rest 22-27 % faster (strips
# of one particle row), but once the flow disorders the particles such
# strips overflow their capacity and the reallocated list is wider: a 2D
# 24 k real run took 11.8-12.7 ms a step against 7.7 ms with 2.
CELLS_PER_REACH = 2
BUILDERS = ("strips", "jax-md")
AUTO_STRIPS_FROM = (
    20_000  # particles; below, jax-md's builder compiles faster and runs as fast
)


@dataclasses.dataclass(frozen=True)
class Neighbours:
    """Static description of the search. cutoff, skin: m.  origin, box: (d,) m.
    rows: particles that get a list (the leading ones; None: all).
    builder: ``"strips"`` or ``"jax-md"`` (module docstring)."""

    cutoff: float
    skin: float
    origin: np.ndarray
    box: np.ndarray
    capacity_multiplier: float
    rows: int | None = None
    builder: str = "strips"

    def __post_init__(self):
        if self.builder not in BUILDERS:
            raise ValueError(
                f"neighbour builder must be one of {BUILDERS}, got {self.builder!r}"
            )
        r_list = self.cutoff + self.skin
        if self.builder == "jax-md":
            displacement, _ = space.free()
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
            return
        side = r_list / CELLS_PER_REACH
        dims = np.maximum(np.ceil(np.asarray(self.box, float) / side), 1).astype(int)
        object.__setattr__(self, "_side", side)
        object.__setattr__(self, "_dims", tuple(int(v) for v in dims))
        object.__setattr__(self, "_update_fn", self._make_update())
        # compiled once per list shape (allocations repeat in a run)
        object.__setattr__(
            self, "_longest", jax.jit(lambda x: self._candidates(x)[2].max())
        )
        object.__setattr__(self, "_count_jit", jax.jit(self._count, static_argnums=1))
        object.__setattr__(
            self, "_build_jit", jax.jit(self._build, static_argnums=(1, 2))
        )

    def _local(self, x: Array) -> Array:
        return x - jnp.asarray(self.origin, dtype=x.dtype)

    # --- the strip builder -------------------------------------------------

    def _cells(self, x: Array) -> tuple[Array, Array]:
        """(N, d) integer cell coordinates and (N,) cell ids (x fastest)."""
        dims = jnp.asarray(self._dims)
        c = jnp.clip(jnp.floor(x / self._side).astype(jnp.int32), 0, dims - 1)
        strides = np.cumprod((1,) + self._dims[:-1])
        return c, jnp.sum(c * jnp.asarray(strides, jnp.int32), axis=1)

    def _candidates(self, x: Array):
        """Per strip: the sorted order, each row's range start and length.
        Returns order (N,), starts (R, S), lengths (R, S); x local (N, d)."""
        n, dim = x.shape
        rows = n if self.rows is None else self.rows
        c, cell = self._cells(x)
        order = jnp.argsort(cell, stable=True)
        n_cells = math.prod(self._dims)
        counts = jnp.bincount(cell, length=n_cells)
        first = jnp.concatenate(
            [jnp.zeros(1, jnp.int32), jnp.cumsum(counts, dtype=jnp.int32)]
        )
        m, nx = CELLS_PER_REACH, self._dims[0]
        strides = jnp.asarray(np.cumprod((1,) + self._dims[:-1])[1:], jnp.int32)
        shifts = jnp.asarray(
            list(itertools.product(range(-m, m + 1), repeat=dim - 1)), jnp.int32
        )  # (S, d - 1): the strips' offsets across x
        cr = c[:rows]
        lo = jnp.maximum(cr[:, 0] - m, 0)[:, None]
        hi = jnp.minimum(cr[:, 0] + m, nx - 1)[:, None]
        other = cr[:, None, 1:] + shifts  # (R, S, d - 1)
        inside = jnp.all((other >= 0) & (other < jnp.asarray(self._dims[1:])), axis=2)
        base = jnp.sum(jnp.clip(other, 0) * strides, axis=2)
        starts = first[base + lo]
        lengths = jnp.where(inside, first[base + hi + 1] - starts, 0)
        return order, starts, lengths

    def _strip_pairs(self, x, order, x_sorted, start, length, strip: int):
        """The candidates of one strip for each row: near (R, strip), true
        where slot m (particle order[start + m]) is a real pair inside the
        list's reach. start, length: (R,) the strip's range in the sorted
        order; x_sorted = x[order], read in runs rather than scattered."""
        n, rows = x.shape[0], start.shape[0]
        slots = jnp.arange(strip, dtype=jnp.int32)
        k = jnp.minimum(start[:, None] + slots, n - 1)
        j = order[k]
        dx = x_sorted[k] - x[:rows, None, :]
        near = (slots < length[:, None]) & (j != jnp.arange(rows)[:, None])
        return near & (jnp.sum(dx * dx, axis=-1) < (self.cutoff + self.skin) ** 2)

    def _near_words(self, x: Array, strip: int):
        """The strips' candidates of each row as bit masks: bit m of word q
        is set if slot m of the word's run of the sorted order (``bases`` +
        m) holds a real pair inside the list's reach. Each strip gives
        ceil(strip / 32) words; an all-zero word closes the row. The 5
        strips of 2D are packed side by side (the 2D 90 k rebuild 34 ms,
        54-59 in a loop); the 25 of 3D one at a time in a loop, as fast as
        side by side there and with 70 MB of temporaries instead of 505.
        Returns order (N,), words (R, W + 1) uint32, bases (R, W + 1),
        lengths (R, S)."""
        order, starts, lengths = self._candidates(x)
        x_sorted = x[order]
        rows, n_strips = starts.shape
        per = -(-strip // 32)  # words per strip

        def packed(s):  # (R, per): strip s's words
            near = self._strip_pairs(
                x, order, x_sorted, starts[:, s], lengths[:, s], strip
            )
            words = []
            for lo in range(0, strip, 32):
                bits = near[:, lo : lo + 32].astype(jnp.uint32)
                shifts = jnp.arange(bits.shape[1], dtype=jnp.uint32)
                words.append(jnp.sum(bits << shifts, axis=1, dtype=jnp.uint32))
            return jnp.stack(words, axis=1)

        end = jnp.zeros((rows, 1), jnp.uint32)
        if x.shape[1] == 2:
            words = jnp.concatenate([packed(s) for s in range(n_strips)] + [end], 1)
        else:
            words = jnp.zeros((rows, n_strips * per + 1), jnp.uint32)
            words = lax.fori_loop(
                0,
                n_strips,
                lambda s, w: lax.dynamic_update_slice(w, packed(s), (0, s * per)),
                words,
            )
        bases = starts[:, :, None] + 32 * jnp.arange(per, dtype=jnp.int32)
        bases = jnp.pad(bases.reshape(rows, n_strips * per), ((0, 0), (0, 1)))
        return order, words, bases, lengths

    def _build(self, x: Array, width: int, strip: int, old: Array | None = None):
        """Rebuild from local positions x (N, d): (idx (N, width), error code,
        most neighbours of a row, longest strip).

        The rows' near masks are packed into bit words (``_near_words``) and
        the list filled one column at a time, each column taking every row's
        lowest set bit (count trailing zeros) and clearing it: the same list,
        in the same order, as compacting the masks with a running count and
        a scatter, in 34 ms instead of 74-79 at 2D 90 k on this CPU (the
        scatter cost 7 ns an element; ``experiments/bench/ab.md``). ``old`` (N, width): the list being
        replaced; the new one is written into its buffer, so that the in-step
        ``lax.cond`` need not copy the list when it does not rebuild."""
        n = x.shape[0]
        order, words, bases, lengths = self._near_words(x, strip)
        rows, last = words.shape[0], words.shape[1] - 1
        me = jnp.arange(rows)
        # the first word at or after each one that has a bit left (last: none)
        ahead = jnp.where(words != 0, jnp.arange(last + 1, dtype=jnp.int32), last)
        ahead = lax.cummin(ahead, axis=1, reverse=True)

        def column(carry, _):
            q, word = carry  # (R,) the word being read and its bits left
            low = word & (~word + jnp.uint32(1))
            slot = bases[me, q] + (31 - lax.clz(low)).astype(jnp.int32)
            j = jnp.where(q < last, order[jnp.minimum(slot, n - 1)], n)
            word = word & (word - jnp.uint32(1))
            q = jnp.where(word == 0, ahead[me, jnp.minimum(q + 1, last)], q)
            word = jnp.where(word == 0, words[me, q], word)
            return (q, word), j.astype(jnp.int32)

        q0 = ahead[:, 0]
        _, columns = lax.scan(column, (q0, words[me, q0]), None, length=width)
        if old is None:
            idx = jnp.full((n, width), n, jnp.int32)
        else:  # an elementwise op on the dead list: XLA reuses its buffer
            idx = jnp.minimum(old, 0) + n
        idx = lax.dynamic_update_slice(idx, columns.T, (0, 0))
        most = _most(words)
        longest = jnp.max(lengths, initial=0)
        code = jnp.where(most > width, int(_PEC.NEIGHBOR_LIST_OVERFLOW), 0)
        code |= jnp.where(longest > strip, int(_PEC.CELL_LIST_OVERFLOW), 0)
        return idx, code.astype(jnp.uint8), most, longest

    def _count(self, x: Array, strip: int):
        """(most neighbours of a row, longest strip) at local positions x,
        without building the list (for ``allocate``)."""
        _, words, _, lengths = self._near_words(x, strip)
        return _most(words), jnp.max(lengths, initial=0)

    def _make_update(self):
        half2 = (0.5 * self.skin) ** 2

        def rebuild(x, nbr):
            idx, code, _, _ = self._build(
                x, nbr.max_occupancy, nbr.cell_list_capacity, nbr.idx
            )
            error = partition.PartitionError(nbr.error.code | code)
            return dataclasses.replace(nbr, idx=idx, reference_position=x, error=error)

        def update(x, nbr):
            far = jnp.max(jnp.sum((x - nbr.reference_position) ** 2, axis=1)) > half2
            return lax.cond(far, rebuild, lambda x, nbr: nbr, x, nbr)

        update.rebuild = rebuild
        return update

    # --- the interface -----------------------------------------------------

    def allocate(self, x: Array, extra_capacity: int = 0) -> NeighborList:
        """Build a list sized for positions x (N, d) (host side, not jittable):
        capacity_multiplier times the largest row, plus extra_capacity."""
        x = self._local(jnp.asarray(x))
        if self.builder == "jax-md":
            return self._fns.allocate(x, extra_capacity=extra_capacity)
        longest = max(int(self._longest(x)), 1)
        strip = int(math.ceil(longest * self.capacity_multiplier)) + extra_capacity
        most = int(self._count_jit(x, strip)[0])
        width = int(math.ceil(most * self.capacity_multiplier)) + extra_capacity
        return self._listed(x, width, strip)

    def allocate_shared(self, xs, extra_capacity: int = 0) -> list[NeighborList]:
        """Lists of one shape for several particle sets xs (each (N, d), one
        N): sized as ``allocate`` sizes each, to the largest of them, so
        that they stack (the slabs of ``sharded.py``). Strip builder only."""
        if self.builder != "strips":
            raise ValueError("allocate_shared needs the 'strips' builder")
        xs = [self._local(jnp.asarray(x)) for x in xs]
        longest = max(max(int(self._longest(x)) for x in xs), 1)
        strip = int(math.ceil(longest * self.capacity_multiplier)) + extra_capacity
        most = max(int(self._count_jit(x, strip)[0]) for x in xs)
        width = int(math.ceil(most * self.capacity_multiplier)) + extra_capacity
        return [self._listed(x, width, strip) for x in xs]

    def _listed(self, x, width: int, strip: int) -> NeighborList:
        idx, code, _, _ = self._build_jit(x, width, strip)
        return partition.NeighborList(
            idx=idx,
            reference_position=x,
            error=partition.PartitionError(code),
            cell_list_capacity=strip,
            max_occupancy=width,
            format=partition.Dense,
            cell_size=self._side,
            cell_list_fn=None,
            update_fn=self._update_fn,
        )

    def update(self, x: Array, nbr: NeighborList) -> NeighborList:
        """Rebuild within the allocated capacity if anything moved > skin/2."""
        return nbr.update(self._local(x))

    def moved2(self, x: Array, nbr: NeighborList) -> Array:
        """(N,) squared displacement since the list was built, m^2."""
        return jnp.sum((self._local(x) - nbr.reference_position) ** 2, axis=1)

    def rebuild(self, x: Array, nbr: NeighborList) -> NeighborList:
        """Rebuild now, whatever the displacement (keeps the capacity)."""
        if self.builder == "jax-md":
            far = jnp.full_like(nbr.reference_position, jnp.inf)
            return nbr.set(reference_position=far).update(self._local(x))
        return self._update_fn.rebuild(self._local(x), nbr)


def _most(words: Array) -> Array:
    """Most neighbours of a row: the largest count of set bits in a row of
    the (R, W) mask words, () int32."""
    counts = jnp.sum(lax.population_count(words), axis=1)
    return jnp.max(counts, initial=0).astype(jnp.int32)


def builder_for(choice: str, n_particles: int) -> str:
    """The builder that ``numerics.neighbour_builder`` names; ``auto``: strips
    from AUTO_STRIPS_FROM particles (where they run several times faster),
    jax-md below (about a second less compilation per list shape, same speed)."""
    if choice != "auto":
        return choice
    return "strips" if n_particles >= AUTO_STRIPS_FROM else "jax-md"


def with_overflow(nbr: NeighborList, flag) -> NeighborList:
    """nbr with its overflow bit raised where ``flag`` (a traced bool) is
    true: another buffer sized with the list ran out of room (the slabs of
    ``sharded.py``), so that ``rollout.drive`` reallocates."""
    bit = jnp.where(flag, int(_PEC.NEIGHBOR_LIST_OVERFLOW), 0)
    code = nbr.error.code | bit.astype(nbr.error.code.dtype)
    return nbr.set(error=partition.PartitionError(code))


def overflowed(nbr: NeighborList) -> bool:
    """True if a rebuild since allocation ran out of room (host side; in
    any member of a batched list)."""
    return bool(np.any(np.asarray(nbr.did_buffer_overflow)))
