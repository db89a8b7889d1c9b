"""A batch of wave heights in one compiled program: ``jax.vmap`` over B
reservoir heights h0 of one bridge case.

Same shapes for every member. Each member is the ordinary scene of its own h0
(``Simulation.from_config`` with ``bridge.reservoir_height = h0``: its own
lattice and its own hydrostatic squeeze), padded to the particle count of the
tallest member: the ``n_fluid(tallest) - n_fluid(h0)`` missing fluid rows are
inserted, as ``Tag.INACTIVE`` rows, right after the member's fluid rows, so that
the deck, the walls and the dummies sit on the same rows in every member (and
``fluid.row_counts`` of the tallest member's tags serves all). INACTIVE rows
take part in nothing (every kernel masks them as neighbours; they are not
moved and are left out of the error and stale-list checks) and are parked
on a lattice in the upper half of the headroom above the tank
(``padding_positions``), inside the domain box, at a spacing above
r_e + skin when the headroom allows it (then they are nobody's neighbours,
not even each other's; at a closer spacing, down to l0, they only meet each
other, and add to the cell list no more than fluid of the same density).

Own numbers for every member. The members' ``Params`` are stacked beside
their states: each keeps its own c (10) from its own u_max (2 sqrt(g H), H
its tallest water column, unless the case sets ``u_max``) and runaway
speed; all take one dt, the smallest of their stable steps
(``shared_step``). A separate run of the member's own simulation (built
with that dt) is the reference that a member reproduces.

Stepping, by the engine (``rollout.make_chunk(batched=True)``,
``rollout.drive``). ``fluid.make_step(..., update_list=False)``: the step never
rebuilds the neighbour list (under ``vmap`` jax-md's conditional rebuild
would become a rebuild in every step); the list is rebuilt for all members
together either every ``rebuild_every`` steps (``rebuild="every"``: the
members stay independent, one ``vmap`` of each chunk) or, by default, when
any member's particles moved more than ``trigger`` * skin / 2 since the last
build (``rebuild="any"``: one ``lax.cond`` on a predicate reduced over the
batch, so that a step costs no rebuild when no member needs one). A particle
that moves more than skin / 2 before the next rebuild raises
``Error.STALE_LIST`` in its member. The list is allocated once, on the member
that needs the widest rows, with ``extra_capacity`` more; after every chunk
the host checks each member's overflow bit (a chunk that overflowed in any
member is re-run from its start with a wider list) and each member's error
flags.

Bearings. The deck is held with the capacity ``capacity`` (in deck weights
M g; inf: it never fails and ``state.bearings.peak_uplift`` is the peak net
uplift of the filtered load over the whole run) or a finite one (members fail
by (16) on their own).

Devices. With several devices the batch axis is sharded over a 1-D mesh
(``jax.sharding.NamedSharding``, axis ``"batch"``); B must then be a multiple
of the device count used (``shard`` takes the largest count that divides B).

Typical use::

    batch = WaveBatch.build(cfg, [0.14, 0.18, 0.22])
    out = batch.run(2000)              # host loop over chunks
    out.peak_uplift                    # (B,) N per metre (2D)
"""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from . import fluid
from .config import Config
from .neighbours import NeighborList, Neighbours
from .params import Params, Static
from .state import Error, State, Tag


def member_config(
    cfg: Config, h0: float, capacity: float, seed: int | None = None
) -> Config:
    """``cfg`` with reservoir height ``h0`` m and the bearing capacity
    ``capacity`` (deck weights; inf: never fails); with ``seed``, the seed
    of the start's jitter (``scene.seed``)."""
    b = dataclasses.replace(
        cfg.bridge, reservoir_height=float(h0), bearing_capacity=float(capacity)
    )
    out = dataclasses.replace(cfg, bridge=b)
    if seed is not None:
        out = dataclasses.replace(out, scene=dataclasses.replace(cfg.scene, seed=seed))
    return out


def shared_step(cfgs) -> float:
    """The time step every member takes, s: the smallest of the members' own
    (``build.timing``: c (10) of each member from its own u_max), so that
    one dt is stable for all. From the configurations alone (no particles
    built: the members are built once, with that dt)."""
    from . import bridge, scene
    from .build import timing

    return min(timing(c, scene.fluid_height(bridge.expand(c))).dt for c in cfgs)


def padding_positions(
    n: int,
    domain_lo,
    domain_hi,
    top: float,
    l0: float,
    r_list: float,
) -> tuple[np.ndarray, float]:
    """``n`` parking places for INACTIVE rows, (n, d) m, and their spacing m.

    A lattice in the upper half of the headroom between ``top`` (the tank's
    top, m) and ``domain_hi``, half a list radius ``r_list`` (r_e + skin, m)
    inside the domain box; the spacing is 1.05 r_list (nobody's neighbours)
    when that fits n places, else the largest that does, down to l0; places
    are filled from the top down. Raises ValueError if not even l0 fits."""
    lo = np.asarray(domain_lo, float).copy()
    hi = np.asarray(domain_hi, float).copy()
    dim = len(lo)
    margin = 0.5 * r_list
    lo[:-1] += margin
    hi -= margin
    lo[-1] = max(top + 0.5 * (hi[-1] + margin - top), top + r_list)
    if n == 0:
        return np.zeros((0, dim)), 1.05 * r_list
    spacing = 1.05 * r_list
    while True:
        counts = np.floor((hi - lo) / spacing).astype(int) + 1
        if np.all(hi > lo) and int(np.prod(counts)) >= n:
            break
        if spacing <= l0 * (1 + 1e-12):
            raise ValueError(
                f"{n} padding particles do not fit in the headroom above z = {top} m "
                f"at spacing l0 = {l0} m: raise scene.headroom"
            )
        spacing = max(l0, spacing * 0.95)
    axes = [lo[a] + spacing * np.arange(counts[a]) for a in range(dim)]
    axes[-1] = axes[-1][::-1]  # top rows first
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
    grid = grid[np.lexsort((*grid[:, :-1].T[::-1], -grid[:, -1]))]
    return grid[:n], float(spacing)


def pad_state(state: State, n_fluid: int, x_pad: np.ndarray) -> State:
    """``state`` with len(x_pad) INACTIVE rows at ``x_pad`` (P, d) m inserted
    after its first ``n_fluid`` rows (at rest, n = p = 0), so that the rows
    after them (bodies, walls, dummies) sit where the tallest member has
    them."""
    pt = state.particles
    n_pad = len(x_pad)
    if n_pad == 0:
        return state
    tag = np.asarray(pt.tag)
    if not np.all(tag[:n_fluid] == Tag.FLUID) or np.any(tag[n_fluid:] == Tag.FLUID):
        raise ValueError("pad_state needs the fluid rows first (as scene.build)")
    f = pt.x.dtype

    def insert(a, fill):
        fill = jnp.broadcast_to(jnp.asarray(fill, a.dtype), (n_pad, *a.shape[1:]))
        return jnp.concatenate([a[:n_fluid], fill, a[n_fluid:]])

    particles = pt.replace(
        x=insert(pt.x, jnp.asarray(x_pad, f)),
        v=insert(pt.v, 0.0),
        p=insert(pt.p, 0.0),
        n=insert(pt.n, 0.0),
        tag=insert(pt.tag, int(Tag.INACTIVE)),
        diffused=None if pt.diffused is None else insert(pt.diffused, 0.0),
    )
    return state.replace(particles=particles)


def stack(trees) -> object:
    """Stack pytrees of equal structure along a new leading (batch) axis."""
    return jax.tree.map(lambda *a: jnp.stack(a), *trees)


def unstack(tree, b: int) -> object:
    """Member ``b`` of a batched pytree."""
    return jax.tree.map(lambda a: a[b], tree)


def broadcast(tree, size: int) -> object:
    """A pytree repeated ``size`` times along a new leading axis."""
    return jax.tree.map(lambda a: jnp.broadcast_to(a, (size, *jnp.shape(a))), tree)


def mesh_for(size: int, devices=None) -> Mesh | None:
    """A 1-D mesh (axis ``"batch"``) over the largest number of ``devices``
    (default: all) that divides the batch ``size``; None with one device."""
    devices = list(jax.devices() if devices is None else devices)
    n = max(k for k in range(1, len(devices) + 1) if size % k == 0)
    if n == 1:
        return None
    return Mesh(np.asarray(devices[:n]), ("batch",))


def shard(tree, mesh: Mesh | None):
    """Place a batched pytree with its leading axis split over ``mesh``."""
    if mesh is None:
        return tree
    spec = NamedSharding(mesh, PartitionSpec("batch"))
    return jax.device_put(tree, spec)


@dataclasses.dataclass
class BatchResult:
    """What ``WaveBatch.run`` returns (B members, T steps).

    heights: (B,) h0, m.  force, load: (B, T, 3) the deck's per-step F of (13)
    and the bearings' filtered load, N (per metre in 2D).  peak_uplift: (B,)
    the largest filtered F_v while held, N (``state.bearings.peak_uplift``).
    peak_horizontal: (B,) N.  held: (B,) bool.  failed_time: (B,) s (nan:
    held to the end).  weight: (B,) M g, N.  error: (B,) int ``Error`` flags.
    wall_s: s of the run (compilation included); compile_s: of the first
    chunk's compilation alone.  rebuilds: list rebuilds.  steps: T.
    """

    heights: np.ndarray
    force: np.ndarray
    load: np.ndarray
    peak_uplift: np.ndarray
    peak_horizontal: np.ndarray
    held: np.ndarray
    failed_time: np.ndarray
    weight: np.ndarray
    error: np.ndarray
    wall_s: float
    compile_s: float
    rebuilds: int
    steps: int
    reallocations: int


@dataclasses.dataclass(eq=False)
class WaveBatch:
    """B members of one bridge case that differ in h0 (see the module doc).

    cfg: the case.  heights: (B,) h0, m.  sims: the members' own simulations
    (unpadded; ``sims[b].state`` is the reference start of member b).
    params, states: the batched ``Params`` (each member its own c, runaway
    speed and deck) and padded ``State``.  static, neighbours: shared.
    tag: (N,) the tallest member's tags.  body: the deck.  n_pad: (B,)
    INACTIVE rows of each member.  pad_spacing: m.  capacity: of the
    bearings, deck weights.  dt: the shared step, s.  mesh: of the batch
    axis or None.
    """

    cfg: Config
    heights: np.ndarray
    sims: list
    params: Params
    states: State
    static: Static
    neighbours: Neighbours
    tag: np.ndarray
    body: int
    n_pad: np.ndarray
    pad_spacing: float
    capacity: float
    dt: float
    mesh: Mesh | None = None
    extra_capacity: int = 8
    nbr: NeighborList | None = None
    reallocations: int = 0

    @classmethod
    def build(
        cls,
        cfg: Config,
        heights,
        capacity: float = math.inf,
        extra_capacity: int = 8,
        devices=None,
        settle: bool = True,
        seeds=None,
    ) -> WaveBatch:
        """Build, pad and stack the members (host side). ``capacity``: the
        bearing capacity in deck weights (inf: held throughout); devices: for
        the mesh (default all; one device: no sharding); settle: run each
        member's ``time.settle`` (if any) before padding; seeds: (B,) seeds
        of each member's jitter of the fluid's start (``scene.seed``; needs
        ``scene.jitter`` > 0), so that members of one h0 differ."""
        from .rollout import Simulation

        if not cfg.bridge.enabled:
            raise ValueError("a wave batch needs a [bridge] with enabled = true")
        heights = np.asarray(heights, float)
        if seeds is None:
            seeds = [None] * len(heights)
        elif len(seeds) != len(heights):
            raise ValueError(
                f"{len(seeds)} seeds for {len(heights)} heights: give one seed per member"
            )
        elif cfg.scene.jitter <= 0:
            raise ValueError(
                "seeds without jitter give identical members: set scene.jitter > 0 "
                "(in l0, e.g. scene.jitter=0.01)"
            )
        cfgs = [
            member_config(cfg, h, capacity, seed)
            for h, seed in zip(heights, seeds, strict=True)
        ]
        dt = shared_step(cfgs)
        sims = [Simulation.from_config(c, dt=dt) for c in cfgs]
        for s in sims:
            s.extra_capacity = extra_capacity
            if settle and s.cfg.time.settle > 0:
                s.settle()
        n_fluid = np.asarray(
            [int(np.sum(np.asarray(s.particles.tag) == Tag.FLUID)) for s in sims]
        )
        tall = int(np.argmax(n_fluid))
        n_pad = n_fluid[tall] - n_fluid
        nb = sims[tall].neighbours
        x_pad, spacing = padding_positions(
            int(n_pad.max()),
            sims[0].particles.domain_lo,
            sims[0].particles.domain_hi,
            cfg.scene.tank[-1],
            cfg.numerics.l0,
            nb.cutoff + nb.skin,
        )
        states = [
            pad_state(s.state, int(n_fluid[b]), x_pad[: n_pad[b]])
            for b, s in enumerate(sims)
        ]
        ref = states[tall]
        rest = slice(int(n_fluid[tall]), None)
        for st in states:  # deck, walls and dummies on the same rows
            np.testing.assert_array_equal(
                np.asarray(st.particles.tag[rest]), np.asarray(ref.particles.tag[rest])
            )
            np.testing.assert_array_equal(
                np.asarray(st.particles.x[rest]), np.asarray(ref.particles.x[rest])
            )
        tag = np.asarray(ref.particles.tag)
        # rows of the padded layout (the tallest member's; the others' padding
        # sits inside its fluid rows)
        static = dataclasses.replace(sims[tall].static, rows=fluid.row_counts(tag))
        nb = dataclasses.replace(nb, rows=static.rows[1])
        mesh = mesh_for(len(heights), devices)
        out = cls(
            cfg=cfg,
            heights=heights,
            sims=sims,
            params=shard(stack([s.params for s in sims]), mesh),
            states=shard(stack(states), mesh),
            static=static,
            neighbours=nb,
            tag=tag,
            body=static.n_bodies - 1,
            n_pad=n_pad,
            pad_spacing=spacing,
            capacity=float(capacity),
            dt=dt,
            mesh=mesh,
            extra_capacity=extra_capacity,
        )
        out.nbr = out.allocate(out.states, extra_capacity)
        return out

    @property
    def size(self) -> int:
        return len(self.heights)

    @property
    def n_particles(self) -> int:
        return int(self.tag.shape[0])

    def allocate(self, states: State, extra: int) -> NeighborList:
        """The batch's list: allocated on the member that needs the widest
        rows, with ``extra`` more, repeated over the batch."""
        widths = [
            int(self.neighbours.allocate(states.particles.x[b]).idx.shape[1])
            for b in range(self.size)
        ]
        dense = int(np.argmax(widths))
        nbr = self.neighbours.allocate(states.particles.x[dense], extra)
        return shard(broadcast(nbr, self.size), self.mesh)

    def chunk_fn(self, chunk_steps: int, rebuild: str, rebuild_every: int, trigger):
        """The jitted batched chunk of the engine (``rollout.make_chunk``)."""
        from .rollout import make_chunk

        key = (chunk_steps, rebuild, rebuild_every, trigger)
        cache = self.__dict__.setdefault("_chunks", {})
        if key not in cache:
            k = self.body
            every = rebuild == "every"
            cache[key] = jax.jit(
                make_chunk(
                    fluid.make_step(self.static, self.neighbours, update_list=False),
                    self.neighbours,
                    chunk_steps // rebuild_every if every else chunk_steps,
                    rebuild_every if every else 1,
                    record_step=lambda s: {
                        "force": s.force[:, k],
                        "load": s.bearings.load[:, k],
                    },
                    rebuild="frame" if every else "moved",
                    trigger=trigger,
                    batched=True,
                )
            )
        return cache[key]

    def run(
        self,
        n_steps: int,
        chunk_steps: int = 200,
        rebuild: str = "any",
        rebuild_every: int = 8,
        trigger: float = 0.6,
        stop_on_error: bool = True,
    ) -> BatchResult:
        """Advance every member ``n_steps`` steps from ``self.states`` (which
        it then holds), in chunks of ``chunk_steps`` (the last one shorter),
        by the engine's host driver (``rollout.drive``): a chunk whose list
        overflowed in any member is re-run with a wider list; error flags
        raise a ``SimulationError`` naming the members, unless
        ``stop_on_error`` is False. rebuild: "any" (rebuild when a particle
        of any member moved ``trigger`` * skin / 2) or "every"
        (``rebuild_every`` steps; n_steps and chunk_steps multiples of it)."""
        from .rollout import drive

        if rebuild not in ("any", "every"):
            raise ValueError(f"rebuild must be any or every, got {rebuild!r}")
        per = rebuild_every if rebuild == "every" else 1
        if n_steps % per or chunk_steps % per:
            raise ValueError(
                f"n_steps = {n_steps} and chunk_steps = {chunk_steps} must be "
                f"multiples of rebuild_every = {rebuild_every}"
            )
        chunk = self.chunk_fn(chunk_steps, rebuild, per, trigger)
        t0 = time.perf_counter()
        tc = time.perf_counter()
        chunk.lower(self.params, self.states, self.nbr, chunk_steps // per).compile()
        compile_s = time.perf_counter() - tc
        traces = []

        def explain(out, k):
            err = np.asarray(out["error"][k])
            bad = np.nonzero(err)[0]
            flags = [repr(Error(int(err[b]))) for b in bad]
            return (
                f"members {bad.tolist()} (h0 = {self.heights[bad].tolist()} m) raised "
                f"{flags} by step {int(np.max(self.states.step)) + (k + 1) * per}"
            )

        start_rebuilds = int(np.max(np.asarray(self.states.rebuilds)))
        states, self.nbr, stats, self.extra_capacity = drive(
            chunk,
            self.params,
            self.states,
            self.nbr,
            n_steps // per,
            chunk_steps // per,
            self.allocate,
            on_output=lambda o: traces.append(o["steps"]),
            explain=explain,
            extra_capacity=self.extra_capacity,
            stop_on_error=stop_on_error,
        )
        self.states = states
        self.reallocations += stats.reallocations
        wall = time.perf_counter() - t0

        def series(key):  # (frames, per, B, 3) chunks -> (B, T, 3)
            a = np.concatenate([t[key] for t in traces])
            return a.reshape(-1, *a.shape[2:]).swapaxes(0, 1)

        s = jax.device_get(self.states)
        k = self.body
        failed = np.asarray(s.bearings.failed_step[:, k])
        return BatchResult(
            heights=self.heights,
            force=series("force"),
            load=series("load"),
            peak_uplift=np.asarray(s.bearings.peak_uplift[:, k]),
            peak_horizontal=np.asarray(s.bearings.peak_horizontal[:, k]),
            held=np.asarray(s.bearings.held[:, k]),
            failed_time=np.where(failed >= 0, failed * self.dt, np.nan),
            weight=np.asarray(self.params.bodies.mass[:, k]) * self.cfg.physics.g,
            error=np.asarray(s.error),
            wall_s=wall,
            compile_s=compile_s,
            rebuilds=int(np.max(s.rebuilds)) - start_rebuilds,
            steps=n_steps,
            reallocations=self.reallocations,
        )

    def positions(self, b: int) -> np.ndarray:
        """(N_b, d) member b's positions without its INACTIVE rows, m, in the
        row order of its own (unpadded) simulation."""
        x = np.asarray(self.states.particles.x[b])
        return x[np.asarray(self.states.particles.tag[b]) != Tag.INACTIVE]


def separate_run(sim, n_steps: int, chunk_steps: int = 200) -> dict:
    """The reference for one member: the ordinary solver (the step with its
    in-step list updates) by the engine (``rollout.make_chunk`` with the
    list's own updates only, ``rollout.drive``) from ``sim.state`` for
    ``n_steps``. Returns x (N, d) m, peak_uplift N, load (T, 3) N, wall_s s
    (its own compilation included), compile_s, error flags, x_at {step:
    (N, d) positions after each chunk}, state."""
    from .rollout import drive, make_chunk

    t0 = time.perf_counter()
    body = sim.static.n_bodies - 1
    chunk = jax.jit(
        make_chunk(
            fluid.make_step(sim.static, sim.neighbours),
            sim.neighbours,
            chunk_steps,
            1,
            record_step=lambda s: s.bearings.load[body],
            rebuild="none",
        )
    )
    nbr = sim.allocate(sim.state, 8)
    tc = time.perf_counter()
    chunk.lower(sim.params, sim.state, nbr, chunk_steps).compile()
    compile_s = time.perf_counter() - tc
    state, loads, done, x_at, extra = sim.state, [], 0, {}, 8
    while done < n_steps:
        length = min(chunk_steps, n_steps - done)
        state, nbr, _, extra = drive(
            chunk,
            sim.params,
            state,
            nbr,
            length,
            chunk_steps,
            sim.allocate,
            on_output=lambda o: loads.append(o["steps"].reshape(-1, 3)),
            extra_capacity=extra,
            stop_on_error=False,
        )
        done += length
        x_at[done] = np.asarray(state.particles.x)
    return {
        "x": np.asarray(state.particles.x),
        "peak_uplift": float(state.bearings.peak_uplift[body]),
        "load": np.concatenate(loads),
        "wall_s": time.perf_counter() - t0,
        "compile_s": compile_s,
        "error": int(state.error),
        "x_at": x_at,
        "state": state,
    }


def fragility(peak, median: float, beta: float):
    """P(F_d < peak): the probability that a lognormal bearing capacity F_d
    (``median``, log-standard deviation ``beta``; same units as ``peak``,
    e.g. N or deck weights) is below the peak uplift ``peak`` (array):
    Phi(ln(peak / median) / beta) for peak > 0, and 0 where the peak is not
    an uplift (peak <= 0: the deck presses on its bearings)."""
    from scipy.special import ndtr

    peak = np.asarray(peak, float)
    safe = np.where(peak > 0, peak, median)
    return np.where(peak > 0, ndtr(np.log(safe / median) / beta), 0.0)
