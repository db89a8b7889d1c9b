"""One run across several devices: slabs along x, halos and migration by
``ppermute`` inside ``jax.shard_map`` (issue 20).

The domain is cut into S slabs along x (the axis a bore travels) at the
``Layout.bounds``; device s owns the particles whose x lies in slab s. Each
device steps an array of E = M + C + 2H rows laid out as

    [ 0, M)            the M body particles, on every device
    [ M, M + C)        the particles it owns (C: the slab's capacity)
    [ M + C, ... + H)  the halo from the slab on its left (H: halo capacity)
    [ M + C + H, E)    the halo from the slab on its right

with the one-device step (``fluid.make_step``) unchanged: the halo is the
particles within ``Layout.reach`` = 3 r + skin + l0 of the slab (r the
largest radius), because an owned particle's new state depends on what lies
within three reaches (the predictor at r^k, the number density at r*, the
gradient of the pressure there); the halo's own results are wrong at its
outer edge and are dropped, and the next step's exchange brings the owners'
values again. One exchange per step, three passes of redundant work in the
halo; slabs must be at least ``reach`` + skin wide.

Body particles are on every device: after the fluid step each body row takes
the values of the slab its particle lies in (a masked ``psum``), so that the
loads (13)(14), the bearings (16) and the motion (11)(12)(15) are computed
from the same numbers on every device and agree exactly.

The neighbour lists, the halo and the ownership are renewed together, on
every device at once, when any particle has moved ``trigger`` * skin / 2
since the last renewal: owned fluid particles that left their slab migrate
to the neighbouring slab (at most one slab away, as no particle moves more
than skin / 2 between renewals), the halo rows are chosen afresh and each
device rebuilds its list. Between renewals every step sends the same halo
rows' new state. A slab, halo or migration buffer that runs out of room
raises the list's overflow bit, and ``rollout.drive`` re-runs the chunk with
larger allocations (``allocate``), as it does for a list on one device.
Empty rows are INACTIVE and parked on a lattice above the domain, one list
reach apart, where they meet nobody.

Multi-host: call ``jax.distributed.initialize()`` in every process before
anything else (the coordinator address, process count and id come from the
arguments or the cluster's environment); ``jax.devices()`` then lists every
host's devices, and ``run`` over all of them is unchanged.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from . import fluid, io
from .neighbours import NeighborList, Neighbours, with_overflow
from .params import Params, Static
from .probes import ProbeSet
from .rollout import drive, frame_of
from .state import Particles, State, Tag

AXIS = "slab"
SLAB_FULL, HALO_FULL, MIGRATION_FULL = 1, 2, 4
_FIELDS = ("x", "v", "p", "n", "diffused")


@dataclasses.dataclass(frozen=True, eq=False)
class Layout:
    """The static shape of a decomposed run.

    bounds: (S - 1,) the slabs' inner boundaries along x, m (slab s is
    [bounds[s - 1], bounds[s]), the outer two unbounded).  bodies: M, body
    particles (on every device).  capacity: C, rows a slab can own.  halo: H,
    rows per side of halo.  migrate: G, particles that may cross one
    boundary in one direction at one renewal.  reach: m, the halo's width.
    park: (E, d) m, where each row waits while it is empty.
    """

    bounds: tuple[float, ...]
    bodies: int
    capacity: int
    halo: int
    migrate: int
    reach: float
    park: np.ndarray

    @property
    def n_slabs(self) -> int:
        return len(self.bounds) + 1

    @property
    def rows(self) -> int:
        """E, the rows a device steps."""
        return self.bodies + self.capacity + 2 * self.halo


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SlabState:
    """A decomposed run's state; every leaf has a leading slab axis S.

    state: the ``State`` of each device's E rows (its scalars and bodies the
    same on every device).  ids: (S, E) int32, the one-device row of each
    row's particle, -1 where empty.  send: (S, 2, H) int32, the owned rows
    (offset from M) that go to the left [0] and right [1] neighbour's halo,
    C where none.  overflow: (S,) int32 bits SLAB_FULL, HALO_FULL,
    MIGRATION_FULL, OR-ed over the run.  migrated: (S,) int32 particles
    that moved into each slab so far.  halo_rows: (S,) int32 halo rows the
    slab received at the last renewal (both sides).
    """

    state: State
    ids: jax.Array
    send: jax.Array
    overflow: jax.Array
    migrated: jax.Array
    halo_rows: jax.Array

    def replace(self, **changes) -> SlabState:
        return dataclasses.replace(self, **changes)

    @property
    def step(self):
        return self.state.step[0]


def overflow_message(sstate: SlabState, nbr: SlabLists) -> str:
    """What ran out of room in a chunk across slabs (host side): each slab
    whose rows, halo or migration buffer overflowed, with the layout's
    capacities, else the list, for ``rollout.drive``'s message."""
    layout, bits = nbr.layout, np.asarray(sstate.overflow)
    parts = []
    for flag, name, size in (
        (SLAB_FULL, "rows", layout.capacity),
        (HALO_FULL, "halo", layout.halo),
        (MIGRATION_FULL, "migration buffer", layout.migrate),
    ):
        slabs = np.nonzero(bits & flag)[0].tolist()
        if slabs:
            parts.append(f"the {name} of slab(s) {slabs} (capacity {size})")
    # the buffers above raise the list's bit too (``with_overflow``), so the
    # list itself is named only when none of them did
    return " and ".join(parts) or f"a slab's neighbour list (width {nbr.idx.shape[-1]})"


@dataclasses.dataclass(frozen=True, eq=False)
class SlabLists:
    """The devices' neighbour lists (leading slab axis) and the layout they
    were allocated for; what ``rollout.drive`` holds as its "list"."""

    lists: NeighborList
    layout: Layout

    @property
    def idx(self):
        return self.lists.idx

    @property
    def did_buffer_overflow(self):
        return self.lists.did_buffer_overflow


def reach(static: Static, skin: float) -> float:
    """The halo's width, m: three list reaches and a particle spacing."""
    return 3 * static.cutoff + skin + static.l0


def parking(n: int, lo, hi, r_list: float) -> np.ndarray:
    """n places (n, d) m on a lattice 1.05 r_list apart above the box
    [lo, hi] (from one r_list above its top), filled row by row."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    dim, spacing = len(lo), 1.05 * r_list
    across = [
        lo[a]
        + 0.5 * r_list
        + spacing * np.arange(max(1, int((hi[a] - lo[a] - r_list) // spacing) + 1))
        for a in range(dim - 1)
    ]
    per_layer = int(np.prod([len(a) for a in across]))
    layers = -(-n // per_layer)
    up = hi[-1] + r_list + spacing * np.arange(layers)
    grid = np.stack(np.meshgrid(*across, up, indexing="ij"), axis=-1).reshape(-1, dim)
    grid = grid[np.lexsort(grid.T)]  # the lowest layer first
    return grid[:n]


def owners(x: np.ndarray, bounds) -> np.ndarray:
    """The slab of each position's x (N,) int."""
    return np.searchsorted(np.asarray(bounds, float), x, side="right")


def _owned(static: Static, x: np.ndarray, bounds) -> tuple[np.ndarray, np.ndarray]:
    """The one-device rows that are not in a body, and the slab of each
    (host side; body rows are on every slab). x: (N, d) m."""
    others = np.setdiff1d(np.arange(len(x)), np.asarray(static.body_rows, int))
    return others, owners(x[others, 0], bounds)


def plan(
    static: Static,
    state: State,
    neighbours: Neighbours,
    n_slabs: int,
    bounds=None,
    multiplier: float = 1.25,
    extra: int = 0,
) -> Layout:
    """The layout of ``state`` cut into ``n_slabs`` slabs (host side).

    bounds: the S - 1 inner boundaries, m (default: equal counts of the
    particles that are not in a body). Capacities are the largest count
    over the slabs times ``multiplier``, plus ``extra``. Raises ValueError
    where a slab is narrower than the halo, which would then need
    particles from two slabs away."""
    x = np.asarray(state.particles.x, float)
    body = np.asarray(static.body_rows, int)
    w, skin = reach(static, neighbours.skin), neighbours.skin
    if bounds is None:
        others = np.setdiff1d(np.arange(len(x)), body)
        bounds = np.quantile(x[others, 0], np.arange(1, n_slabs) / n_slabs)
    bounds = tuple(float(b) for b in np.sort(np.asarray(bounds, float)))
    if len(bounds) != n_slabs - 1:
        raise ValueError(
            f"{n_slabs} slabs need {n_slabs - 1} bounds, got {len(bounds)}"
        )
    widths = np.diff(bounds)
    if np.any(widths < w + skin):
        raise ValueError(
            f"slabs of {np.round(widths, 4).tolist()} m are narrower than the halo "
            f"({w + skin:.4g} m = 3 r_e + 2 skin + l0): use fewer slabs or a finer l0"
        )
    others, own = _owned(static, x, bounds)
    counts = np.bincount(own, minlength=n_slabs)
    lo = np.array((-np.inf,) + bounds)
    hi = np.array(bounds + (np.inf,))
    xo = x[others, 0]
    halo = max(  # rows one side of a slab sends to its neighbour
        max(
            int(np.sum((own == s) & (xo < lo[s] + w))),
            int(np.sum((own == s) & (xo >= hi[s] - w))),
        )
        for s in range(n_slabs)
    )
    grow = lambda k: int(math.ceil(k * multiplier)) + extra  # noqa: E731
    capacity, halo = grow(counts.max()), grow(max(halo, 1))
    migrate = grow(max(8, halo // 4))
    rows = len(body) + capacity + 2 * halo
    r_list = neighbours.cutoff + neighbours.skin
    park = parking(rows, neighbours.origin, neighbours.origin + neighbours.box, r_list)
    return Layout(bounds, len(body), capacity, halo, migrate, w, park)


def local_neighbours(neighbours: Neighbours, layout: Layout) -> Neighbours:
    """The search of one device: the run's box grown upwards over the
    parking lattice, every row listed, the strip builder."""
    top = layout.park[:, -1].max() + neighbours.cutoff + neighbours.skin
    box = np.asarray(neighbours.box, float).copy()
    box[-1] = max(box[-1], top - neighbours.origin[-1])
    return dataclasses.replace(neighbours, box=box, rows=None, builder="strips")


def local_static(static: Static, layout: Layout) -> Static:
    """The step's ``Static`` on a device: every row in every pass, the
    body rows first."""
    return dataclasses.replace(
        static, rows=None, body_rows=np.arange(layout.bodies, dtype=np.int32)
    )


def decompose(static: Static, state: State, layout: Layout) -> SlabState:
    """The one-device ``state`` laid out on the slabs (host side); the halo
    rows are filled at the first renewal. Raises ValueError if a slab holds
    more than its capacity."""
    pt = jax.device_get(state.particles)
    body = np.asarray(static.body_rows, int)
    others, own = _owned(static, np.asarray(pt.x), layout.bounds)
    m, c = layout.bodies, layout.capacity
    per, ids = [], []
    for s in range(layout.n_slabs):
        mine = others[own == s]
        if len(mine) > c:
            raise ValueError(f"slab {s} holds {len(mine)} particles, capacity {c}")
        rows = np.full(layout.rows, -1)
        rows[:m] = body
        rows[m : m + len(mine)] = mine
        ids.append(rows)
        per.append(_rows_of(pt, rows, layout.park))
    lead = lambda a: np.broadcast_to(np.asarray(a), (layout.n_slabs, *np.shape(a)))  # noqa: E731
    rest = {
        f.name: jax.tree.map(lead, getattr(state, f.name))
        for f in dataclasses.fields(State)
        if f.name != "particles"
    }
    particles = jax.tree.map(lambda *a: np.stack(a), *per)
    s = layout.n_slabs
    return SlabState(
        state=State(particles=particles, **rest),
        ids=np.stack(ids).astype(np.int32),
        send=np.full((s, 2, layout.halo), c, np.int32),
        overflow=np.zeros(s, np.int32),
        migrated=np.zeros(s, np.int32),
        halo_rows=np.zeros(s, np.int32),
    )


def _rows_of(pt: Particles, rows: np.ndarray, park: np.ndarray) -> Particles:
    """The particles of the one-device rows ``rows`` (-1: an empty row,
    parked), host side."""
    empty = rows < 0
    take = np.where(empty, 0, rows)

    def pick(a, fill):
        a = np.asarray(a)[take]
        return np.where(empty.reshape(-1, *([1] * (a.ndim - 1))), fill, a)

    return pt.replace(
        x=np.where(empty[:, None], park, np.asarray(pt.x)[take]).astype(
            np.asarray(pt.x).dtype
        ),
        v=pick(pt.v, 0.0),
        p=pick(pt.p, 0.0),
        n=pick(pt.n, 0.0),
        tag=pick(pt.tag, np.int8(Tag.INACTIVE)).astype(np.int8),
        diffused=None if pt.diffused is None else pick(pt.diffused, 0.0),
    )


def gather(static: Static, sstate: SlabState) -> State:
    """The one-device ``State`` of a decomposed one (host side): each owned
    particle back in its row, the body rows and scalars from slab 0."""
    s = jax.device_get(sstate)
    ids, m = np.asarray(s.ids), len(static.body_rows)
    c = ids.shape[1] - m - 2 * s.send.shape[2]
    pt0 = jax.tree.map(lambda a: np.asarray(a)[0], s.state.particles)
    n_all = int(np.max(ids)) + 1
    body = np.asarray(static.body_rows, int)
    n_all = max(n_all, int(body.max()) + 1 if len(body) else 0)
    out = {}
    for name in _FIELDS + ("tag",):
        a = getattr(s.state.particles, name)
        if a is None:
            out[name] = None
            continue
        a = np.asarray(a)
        full = np.zeros((n_all, *a.shape[2:]), a.dtype)
        owned = ids[:, m : m + c]
        valid = owned >= 0
        full[owned[valid]] = a[:, m : m + c][valid]
        full[body] = np.asarray(getattr(pt0, name))[:m]
        out[name] = full
    rest = {
        f.name: jax.tree.map(lambda a: np.asarray(a)[0], getattr(s.state, f.name))
        for f in dataclasses.fields(State)
        if f.name != "particles"
    }
    return State(particles=pt0.replace(**out), **rest)


class _Slab:
    """``fluid.make_step``'s ``partition`` on one device (inside shard_map)."""

    def __init__(self, layout: Layout, x_bodies):
        self.layout = layout
        bounds = jnp.asarray(layout.bounds, x_bodies.dtype)
        owner = jnp.searchsorted(bounds, x_bodies[:, 0], side="right")
        self.mine = owner == lax.axis_index(AXIS)

    def combine_bodies(self, a):
        mask = self.mine.reshape(-1, *([1] * (a.ndim - 1)))
        return lax.psum(jnp.where(mask, a, jnp.zeros_like(a)), AXIS)

    def checked_tags(self, tag):
        kept = jnp.arange(tag.shape[0]) < self.layout.bodies + self.layout.capacity
        return jnp.where(kept, tag, jnp.int8(Tag.INACTIVE))

    def total(self, n):
        return lax.psum(n, AXIS)

    def any_error(self, flags):
        return any_bits(flags)


def any_bits(flags, bits: int = 8):
    """The bitwise OR of the int flags over the devices."""
    out = jnp.zeros_like(flags)
    for b in range(bits):
        out = out | (lax.pmax((flags >> b) & 1, AXIS) << b)
    return out


def _shift(a, direction: int, n_slabs: int):
    """Send each device's ``a`` to the device ``direction`` (+1: right,
    -1: left) slabs away; the end that has no sender receives zeros."""
    if direction > 0:
        perm = [(i, i + 1) for i in range(n_slabs - 1)]
    else:
        perm = [(i + 1, i) for i in range(n_slabs - 1)]
    return jax.tree.map(lambda b: lax.ppermute(b, AXIS, perm), a)


def _fields(pt: Particles, ids, rows: slice) -> dict:
    """The particle fields and ids (+1, so that 0 means none) of ``rows``."""
    out = {
        k: getattr(pt, k)[rows]
        for k in _FIELDS + ("tag",)
        if getattr(pt, k) is not None
    }
    out["id1"] = ids[rows] + 1
    return out


def _picked(fields: dict, idx) -> dict:
    """The rows idx of ``fields``; an index past the end (C: "none") gives
    a row of zeros, id1 0, which ``_placed`` makes empty."""
    return {
        k: jnp.take(a, idx, axis=0, mode="fill", fill_value=0)
        for k, a in fields.items()
    }


def _placed(block: dict, park):
    """Rows of ``block`` whose id1 is 0 made empty: INACTIVE, at rest at
    their parking place."""
    empty = block["id1"] == 0
    out = {}
    for k, a in block.items():
        if k == "x":
            out[k] = jnp.where(empty[:, None], park.astype(a.dtype), a)
        elif k == "tag":
            out[k] = jnp.where(empty, jnp.int8(Tag.INACTIVE), a)
        elif k == "id1":
            out[k] = a
        else:
            mask = empty.reshape(-1, *([1] * (a.ndim - 1)))
            out[k] = jnp.where(mask, jnp.zeros_like(a), a)
    return out


def _write(pt: Particles, ids, block: dict, start: int):
    """pt and ids with ``block``'s rows written from row ``start``."""
    changes = {
        k: lax.dynamic_update_slice_in_dim(getattr(pt, k), a, start, 0)
        for k, a in block.items()
        if k != "id1"
    }
    ids = lax.dynamic_update_slice_in_dim(ids, block["id1"] - 1, start, 0)
    return pt.replace(**changes), ids


def make_device_step(
    static: Static, neighbours: Neighbours, layout: Layout, trigger=0.6
):
    """The step of one device inside ``shard_map``:
    ``device_step(params, local, nbr, first) -> (local, nbr)``, ``local`` a
    ``SlabState`` without its slab axis. See the module docstring."""
    st = local_static(static, layout)
    m, c, h, g = layout.bodies, layout.capacity, layout.halo, layout.migrate
    n_slabs = layout.n_slabs
    park = jnp.asarray(layout.park)
    edges = np.array((-np.inf,) + layout.bounds + (np.inf,))
    limit2 = (trigger * 0.5 * neighbours.skin) ** 2
    owned = slice(m, m + c)

    def step_fn(params, state, nbr, x_bodies):
        step = fluid.make_step(
            st, neighbours, update_list=False, partition=_Slab(layout, x_bodies)
        )
        return step(params, state, nbr)

    def slab_edges(dtype):
        s = lax.axis_index(AXIS)
        e = jnp.asarray(edges, dtype)
        return e[s], e[s + 1], s

    def exchange(local: SlabState) -> SlabState:
        pt, ids = local.state.particles, local.ids
        mine = _fields(pt, ids, owned)
        to_left, to_right = _picked(mine, local.send[0]), _picked(mine, local.send[1])
        from_left = _placed(_shift(to_right, +1, n_slabs), park[m + c : m + c + h])
        from_right = _placed(_shift(to_left, -1, n_slabs), park[m + c + h :])
        pt, ids = _write(pt, ids, from_left, m + c)
        pt, ids = _write(pt, ids, from_right, m + c + h)
        return local.replace(state=local.state.replace(particles=pt), ids=ids)

    def migrate(local: SlabState) -> SlabState:
        pt, ids = local.state.particles, local.ids
        lo, hi, s = slab_edges(pt.x.dtype)
        mine = _fields(pt, ids, owned)
        x0, real = mine["x"][:, 0], mine["id1"] > 0
        moving = real & (mine["tag"] == Tag.FLUID)
        left, right = moving & (x0 < lo), moving & (x0 >= hi)
        out_l = jnp.nonzero(left, size=g, fill_value=c)[0]
        out_r = jnp.nonzero(right, size=g, fill_value=c)[0]
        got_r = _shift(_picked(mine, out_l), -1, n_slabs)
        got_l = _shift(_picked(mine, out_r), +1, n_slabs)
        stay = dict(mine, id1=jnp.where(real & ~left & ~right, mine["id1"], 0))
        pool = jax.tree.map(lambda *a: jnp.concatenate(a), stay, got_l, got_r)
        order = jnp.argsort(pool["id1"] == 0, stable=True)[:c]
        count = jnp.sum(pool["id1"] > 0)
        block = _placed(jax.tree.map(lambda a: a[order], pool), park[m : m + c])
        pt, ids = _write(pt, ids, block, m)
        arrived = jnp.sum(got_l["id1"] > 0) + jnp.sum(got_r["id1"] > 0)
        full = jnp.where(count > c, SLAB_FULL, 0) | jnp.where(
            (jnp.sum(left) > g) | (jnp.sum(right) > g), MIGRATION_FULL, 0
        )
        # the halo rows to send, chosen from the new owners
        x0, real = block["x"][:, 0], block["id1"] > 0
        w = layout.reach
        to_l = real & (x0 < lo + w) & (s > 0)
        to_r = real & (x0 >= hi - w) & (s < n_slabs - 1)
        send = jnp.stack(
            [
                jnp.nonzero(to_l, size=h, fill_value=c)[0],
                jnp.nonzero(to_r, size=h, fill_value=c)[0],
            ]
        ).astype(jnp.int32)
        full = full | jnp.where((jnp.sum(to_l) > h) | (jnp.sum(to_r) > h), HALO_FULL, 0)
        received = _shift(jnp.sum(to_r), +1, n_slabs) + _shift(
            jnp.sum(to_l), -1, n_slabs
        )
        return local.replace(
            state=local.state.replace(particles=pt),
            ids=ids,
            send=send,
            overflow=local.overflow | full,
            migrated=local.migrated + arrived.astype(jnp.int32),
            halo_rows=received.astype(jnp.int32),
        )

    def renew(local, nbr):
        local = exchange(migrate(local))
        x = local.state.particles.x
        nbr = neighbours.rebuild(x, nbr)
        counted = local.state.replace(rebuilds=local.state.rebuilds + 1)
        return local.replace(state=counted), nbr

    def device_step(params, local: SlabState, nbr, first):
        pt = local.state.particles
        kept = (jnp.arange(pt.x.shape[0]) < m + c) & (pt.tag != Tag.INACTIVE)
        moved = jnp.max(jnp.where(kept, neighbours.moved2(pt.x, nbr), 0.0))
        need = first | (lax.pmax(moved, AXIS) > limit2)
        local, nbr = lax.cond(
            need, renew, lambda loc, nb: (exchange(loc), nb), local, nbr
        )
        nbr = with_overflow(nbr, lax.pmax(local.overflow, AXIS) != 0)
        state, nbr = step_fn(params, local.state, nbr, pt.x[:m])
        if static.rows is not None:  # as on one device: dummies get no (9) sum
            new = state.particles
            no_sum = new.tag == Tag.DUMMY
            state = state.replace(
                particles=new.replace(n=jnp.where(no_sum, 0.0, new.n))
            )
        return local.replace(state=state), nbr

    return device_step


@dataclasses.dataclass
class ShardedRun:
    """A run decomposed over ``n_slabs`` devices (see the module docstring).

    ``chunk`` and ``allocate`` are what ``rollout.drive`` takes, so the
    one-device driver runs it: on an overflow of a list, a slab, a halo or
    a migration buffer the chunk is re-run from its start with every
    allocation grown (``allocate``). bounds: the slabs' inner boundaries
    along x, m (default: equal particle counts). first: capacities of the
    first layout to use instead of the planned ones (keys "capacity",
    "halo", "migrate"; to exercise the reallocation). probes: the case's
    sensors (``Simulation.probes``), recorded at every step as on one
    device; None: none, only the bodies' loads.
    """

    static: Static
    params: Params
    neighbours: Neighbours
    n_slabs: int
    save_every: int
    frames_per_chunk: int = 4
    bounds: tuple | None = None
    multiplier: float = 1.25
    devices: list | None = None
    first: dict | None = None
    probes: ProbeSet | None = None

    def __post_init__(self):
        devices = self.devices or jax.devices()[: self.n_slabs]
        if len(devices) < self.n_slabs:
            raise ValueError(
                f"{self.n_slabs} slabs need {self.n_slabs} devices, "
                f"{len(devices)} present (on CPU, set XLA_FLAGS="
                f"--xla_force_host_platform_device_count={self.n_slabs})"
            )
        self.mesh = Mesh(np.asarray(devices[: self.n_slabs]), (AXIS,))
        self._compiled = {}
        self._base: Layout | None = None
        self._layout: Layout | None = None  # of the last chunk
        self._n = 0

    # --- layouts --------------------------------------------------------

    def start(self, state: State) -> tuple[SlabState, SlabLists]:
        """The one-device ``state`` decomposed, with its lists."""
        self._base = plan(
            self.static,
            state,
            self.neighbours,
            self.n_slabs,
            self.bounds,
            self.multiplier,
        )
        if self.first:
            self._base = _resized(self._base, self.neighbours, **self.first)
        host = decompose(self.static, state, self._base)
        nbr = self._lists(self._base, state, host)
        self._width = nbr.idx.shape[-1]
        self._n = len(state.particles.x)
        return self._on_mesh(host), nbr

    def _lists(
        self, layout: Layout, state: State, host: SlabState, extra: int = 0
    ) -> SlabLists:
        """Each slab's list, one shape, for the one-device ``state`` laid
        out as ``host`` (``decompose``)."""
        local = local_neighbours(self.neighbours, layout)
        xs = _with_halos(self.static, state, layout, host)
        lists = local.allocate_shared(xs, extra)
        stacked = jax.tree.map(lambda *a: jnp.stack(a), *lists)
        return SlabLists(self._on_mesh(stacked), layout)

    def allocate(self, sstate: SlabState, extra: int) -> SlabLists:
        """``rollout.drive``'s reallocation: every capacity (slab, halo,
        migration buffer) grown in proportion to ``extra`` over the first
        list's width, the lists ``extra`` wider."""
        state = gather(self.static, sstate)
        multiplier = self.multiplier * (1 + extra / max(self._width, 1))
        layout = plan(
            self.static,
            state,
            self.neighbours,
            self.n_slabs,
            self._base.bounds,
            multiplier,
        )
        return self._lists(layout, state, decompose(self.static, state, layout), extra)

    def run(self, state: State, n_frames: int, **drive_kw) -> tuple[State, object]:
        """Advance the one-device ``state`` by ``n_frames`` frames across the
        slabs with ``rollout.drive``; returns (the one-device state, the
        drive's stats)."""
        sstate, nbr = self.start(state)
        sstate, nbr, stats, _ = drive(
            self.chunk,
            self.params,
            sstate,
            nbr,
            n_frames,
            self.frames_per_chunk,
            self.allocate,
            explain_overflow=overflow_message,
            **drive_kw,
        )
        self.last, self.last_width = sstate, nbr.idx.shape[-1]
        return gather(self.static, sstate), stats

    def _on_mesh(self, tree):
        sharding = NamedSharding(self.mesh, P(AXIS))
        return jax.tree.map(lambda a: jax.device_put(jnp.asarray(a), sharding), tree)

    # --- the chunk ------------------------------------------------------

    def chunk(self, params: Params, sstate: SlabState, nbr: SlabLists, count=None):
        """``rollout.drive``'s chunk: frames_per_chunk frames of save_every
        steps (only the first ``count`` step). Its records, per frame:
        "error", "step", "bodies", "force" (as the State's) and "front",
        the largest x of the fluid, m."""
        layout = nbr.layout
        if sstate.ids.shape[1] != layout.rows or sstate.send.shape[2] != layout.halo:
            state = gather(self.static, sstate)
            # the diagnostics carry over; the overflow bits must not (they
            # would raise the list's at once)
            counters = {k: getattr(sstate, k) for k in ("migrated", "halo_rows")}
            sstate = self._on_mesh(decompose(self.static, state, layout))
            sstate = sstate.replace(**counters)
        fn = self._compiled.get(id(layout))
        if fn is None:
            fn = self._compiled[id(layout)] = self._compile(layout)
        count = self.frames_per_chunk if count is None else count
        self._layout = layout
        new, lists, out = fn(params, sstate, nbr.lists, jnp.int32(count))
        return new, SlabLists(lists, layout), out

    def _compile(self, layout: Layout):
        local = local_neighbours(self.neighbours, layout)
        device_step = make_device_step(self.static, local, layout)
        frames, every = self.frames_per_chunk, self.save_every
        m, c = layout.bodies, layout.capacity

        def counted(tag):  # the rows a device owns
            rows = jnp.arange(tag.shape[0])
            return jnp.where((rows >= m) & (rows < m + c), tag, jnp.int8(Tag.INACTIVE))

        probes = self.probes or ProbeSet.none(self.static.dim)
        record_step = probes.recorder(counted, lambda a: lax.psum(a, AXIS))

        def body(params, sstate, lists, count):
            local_state = jax.tree.map(lambda a: a[0], sstate)
            nbr = jax.tree.map(lambda a: a[0], lists)

            def one_step(carry, first):
                loc, nb = carry
                loc, nb = device_step(params, loc, nb, first)
                return (loc, nb), record_step(loc.state)

            def go(carry, k):
                firsts = (jnp.arange(every) == 0) & (k == 0)
                return lax.scan(one_step, carry, firsts)

            empty = jax.eval_shape(lambda c: go(c, 0)[1], (local_state, nbr))

            def skip(carry, k):
                return carry, jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), empty)

            def frame(carry, k):
                carry, steps = lax.cond(k < count, go, skip, carry, k)
                loc = carry[0]
                loads = (steps["force"].mean(0), steps["torque"].mean(0))
                return carry, {
                    "steps": steps,
                    "frames": frame_of(loc.state, loads),
                    "ids": loc.ids,
                    "error": loc.state.error,
                    "force": loc.state.force,
                    "front": front(loc, layout),
                }

            (loc, nbr), out = lax.scan(frame, (local_state, nbr), jnp.arange(frames))
            lead = lambda a: a[None]  # noqa: E731
            return jax.tree.map(lead, loc), jax.tree.map(lead, nbr), out

        rows = P(None, AXIS)  # per-row records: each device's rows side by side
        frame_spec = io.Frame(
            **{
                f.name: rows if f.name in _FIELDS + ("tag",) else P()
                for f in dataclasses.fields(io.Frame)
            }
        )
        if self.static.continuity is False:
            frame_spec = dataclasses.replace(frame_spec, diffused=None)
        out_spec = {
            "steps": P(),
            "frames": frame_spec,
            "ids": rows,
            "error": P(),
            "force": P(),
            "front": P(),
        }
        mapped = jax.shard_map(
            body,
            mesh=self.mesh,
            in_specs=(P(), P(AXIS), P(AXIS), P()),
            out_specs=(P(AXIS), P(AXIS), out_spec),
            check_vma=False,
        )
        return jax.jit(mapped)

    def frames(self, out: dict) -> io.Frame:
        """A chunk's ``out["frames"]`` (host arrays, leading frame axis F)
        as one-device frames: each owned row back in its particle's row,
        the body rows from slab 0."""
        fr, ids = out["frames"], np.asarray(out["ids"])
        layout = self._base if self._layout is None else self._layout
        e, m, c = layout.rows, layout.bodies, layout.capacity
        local = np.arange(ids.shape[1]) % e
        owned = (local >= m) & (local < m + c)
        body = np.asarray(self.static.body_rows, int)
        changes = {}
        for name in _FIELDS + ("tag",):
            a = getattr(fr, name)
            if a is None:
                continue
            a = np.asarray(a)
            full = np.zeros((a.shape[0], self._n, *a.shape[2:]), a.dtype)
            for f in range(a.shape[0]):
                take = owned & (ids[f] >= 0)
                full[f, ids[f, take]] = a[f, take]
                full[f, body] = a[f, :m]
            changes[name] = full
        return dataclasses.replace(fr, **changes)


def front(local: SlabState, layout: Layout):
    """The largest x of the fluid over every slab, m (inside shard_map)."""
    pt, m, c = local.state.particles, layout.bodies, layout.capacity
    fluid_x = jnp.where(pt.tag[m : m + c] == Tag.FLUID, pt.x[m : m + c, 0], -jnp.inf)
    return lax.pmax(jnp.max(fluid_x), AXIS)


def _resized(layout: Layout, neighbours: Neighbours, **sizes) -> Layout:
    """``layout`` with the given capacities, its parking lattice resized."""
    out = dataclasses.replace(layout, **sizes)
    r_list = neighbours.cutoff + neighbours.skin
    park = parking(
        out.rows, neighbours.origin, neighbours.origin + neighbours.box, r_list
    )
    return dataclasses.replace(out, park=park)


def _with_halos(static, state: State, layout: Layout, s: SlabState) -> list:
    """Each slab's rows (E, d) with their halo filled from the one-device
    state, as the first renewal fills them (host side, for sizing the
    lists)."""
    x = np.asarray(state.particles.x)
    others, own = _owned(static, x, layout.bounds)
    xo = x[others, 0]
    edges = (-np.inf,) + layout.bounds + (np.inf,)
    m, c, h, w = layout.bodies, layout.capacity, layout.halo, layout.reach
    out = []
    for k in range(layout.n_slabs):
        left = others[(own == k - 1) & (xo >= edges[k] - w)][:h]
        right = others[(own == k + 1) & (xo < edges[k + 1] + w)][:h]
        xk = np.array(np.asarray(s.state.particles.x)[k])
        xk[m + c : m + c + len(left)] = x[left]
        xk[m + c + h : m + c + h + len(right)] = x[right]
        out.append(xk)
    return out


@dataclasses.dataclass
class Slabs:
    """``Simulation.run``'s engine across ``n`` devices:
    ``sim.run(engine=Slabs(4))`` writes what a one-device run writes
    (frames, probes at every step, loads), the settling done before on one
    device."""

    n: int

    def advance(self, sim, on_frames, on_probes, bar, t_start) -> dict:
        """Run ``sim`` from its state to its last frame across the slabs;
        returns ``Simulation.run``'s statistics."""
        run = ShardedRun(
            sim.static,
            sim.params,
            sim.neighbours,
            self.n,
            sim.save_every,
            sim.cfg.time.frames_per_chunk,
            probes=sim.probes,
        )
        handle = sim._outputs(on_frames, on_probes)
        step0 = int(sim.state.step)

        def on_output(out):
            handle({**out, "frames": run.frames(out)})

        sim.state, stats = run.run(
            sim.state,
            sim.n_frames - sim.frame_index,
            on_output=on_output,
            explain=lambda o, k: sim._explain(run.frames(o), k),
            time_of=lambda s: sim.time_of(s.step),
            progress=None if bar is None else bar.update,
        )
        sim.nbr = None  # a one-device list is allocated again when needed
        sim.reallocations += stats.reallocations
        return sim.run_stats(step0, t_start, stats, int(run.last_width)) | {
            "slabs": self.n
        }
