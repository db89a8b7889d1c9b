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

Same numbers for every member. ``vmap`` needs one static ``FluidParams``:
every member is built with ``physics.u_max`` fixed to that of the tallest
(2 sqrt(g H), H its tallest water column, unless the case sets ``u_max``), so
c (10), dt and the runaway speed are the same in all; a separate run with
the same ``u_max`` is the reference that a member reproduces.

Stepping. ``fluid.make_step(..., update_list=False)``: the step never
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
from jax import lax
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from . import fluid
from .config import Config
from .neighbours import NeighborList, Neighbours
from .state import Error, State, Tag


def member_config(cfg: Config, h0: float, u_max: float, capacity: float) -> Config:
    """``cfg`` with reservoir height ``h0`` m, ``physics.u_max`` m/s and the
    bearing capacity ``capacity`` (deck weights; inf: never fails)."""
    b = dataclasses.replace(cfg.bridge, reservoir_height=float(h0))
    b = dataclasses.replace(b, bearing_capacity=float(capacity))
    ph = dataclasses.replace(cfg.physics, u_max=float(u_max))
    return dataclasses.replace(cfg, bridge=b, physics=ph)


def shared_u_max(cfg: Config, heights) -> float:
    """The u_max that every member uses, m/s: ``physics.u_max`` where the case
    sets it, else 2 sqrt(g H) with H the tallest water column of the batch."""
    if cfg.physics.u_max > 0:
        return float(cfg.physics.u_max)
    h = max(max(float(v) for v in heights), cfg.bridge.still_water)
    return 2.0 * math.sqrt(cfg.physics.g * h)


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
    after its first ``n_fluid`` rows (at rest, n = p = 0); the body members'
    row indices shifted past them."""
    pt, mem = state.particles, state.members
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

    particles = dataclasses.replace(
        pt,
        x=insert(pt.x, jnp.asarray(x_pad, f)),
        v=insert(pt.v, 0.0),
        p=insert(pt.p, 0.0),
        n=insert(pt.n, 0.0),
        tag=insert(pt.tag, int(Tag.INACTIVE)),
    )
    index = jnp.where(mem.index >= n_fluid, mem.index + n_pad, mem.index)
    return dataclasses.replace(
        state,
        particles=particles,
        members=dataclasses.replace(mem, index=index.astype(mem.index.dtype)),
    )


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


def make_chunk(
    params: fluid.FluidParams,
    neighbours: Neighbours,
    tag: np.ndarray,
    body: int,
    rebuild: str = "any",
    rebuild_every: int = 8,
    trigger: float = 0.6,
):
    """Jitted ``chunk(states, nbrs, n_steps)`` of a batch (static n_steps).

    states, nbrs: batched (leading axis B) ``State`` and ``NeighborList``.
    Returns (states, nbrs, trace) with trace["force"], trace["load"]: (T, B, 3)
    the deck's (body ``body``) per-step F of (13) and the bearings' filtered
    load, N (per metre in 2D), and trace["rebuilt"]: (T,) bool, the list was
    rebuilt before that step. The list is rebuilt at the chunk's start and,
    with ``rebuild="every"``, every ``rebuild_every`` steps (the chunk is
    ``vmap`` of one member's rebuild + scan), or with ``rebuild="any"`` when
    the largest displacement of an active particle in any member exceeds
    ``trigger`` * skin / 2."""
    if rebuild not in ("any", "every"):
        raise ValueError(f"rebuild must be any or every, got {rebuild!r}")
    step = fluid.make_step(params, neighbours, tag=tag, update_list=False)
    limit2 = (trigger * 0.5 * neighbours.skin) ** 2

    def member_moved(x, tags, nbr):
        return jnp.max(jnp.where(tags != Tag.INACTIVE, neighbours.moved2(x, nbr), 0.0))

    vrebuild = jax.vmap(neighbours.rebuild)
    vstep = jax.vmap(step)
    vmoved = jax.vmap(member_moved)

    def record(s: State, rebuilt):
        return {
            "force": s.force[:, body],
            "load": s.bearings.load[:, body],
            "rebuilt": rebuilt,
        }

    def one_step(carry, k):
        s, nbr = carry
        if rebuild == "every":
            need = k % rebuild_every == 0
        else:
            moved = vmoved(s.particles.x, s.particles.tag, nbr)
            need = (k == 0) | jnp.any(moved > limit2)
        nbr = lax.cond(need, vrebuild, lambda x, n: n, s.particles.x, nbr)
        s, nbr = vstep(s, nbr)
        return (s, nbr), record(s, need)

    def chunk(states: State, nbrs: NeighborList, n_steps: int):
        (states, nbrs), trace = lax.scan(one_step, (states, nbrs), jnp.arange(n_steps))
        return states, nbrs, trace

    return jax.jit(chunk, static_argnums=2)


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
    states: the batched padded ``State``.  params, neighbours: shared.
    tag: (N,) the tallest member's tags (static row counts).  body: the deck.
    n_pad: (B,) INACTIVE rows of each member.  pad_spacing: m.
    capacity: of the bearings, deck weights.  mesh: of the batch axis or None.
    """

    cfg: Config
    heights: np.ndarray
    sims: list
    states: State
    params: fluid.FluidParams
    neighbours: Neighbours
    tag: np.ndarray
    body: int
    n_pad: np.ndarray
    pad_spacing: float
    capacity: float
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
    ) -> WaveBatch:
        """Build, pad and stack the members (host side). ``capacity``: the
        bearing capacity in deck weights (inf: held throughout); devices: for
        the mesh (default all; one device: no sharding); settle: run each
        member's ``time.settle`` (if any) before padding."""
        from .rollout import Simulation

        if not cfg.bridge.enabled:
            raise ValueError("a wave batch needs a [bridge] with enabled = true")
        heights = np.asarray(heights, float)
        u_max = shared_u_max(cfg, heights)
        sims = [
            Simulation.from_config(member_config(cfg, h, u_max, capacity))
            for h in heights
        ]
        for s in sims:
            if settle and s.cfg.time.settle > 0:
                s.nbr = s.neighbours.allocate(s.state.particles.x, extra_capacity)
                s.settle()
        p0 = sims[0].params
        for s in sims[1:]:
            if s.params != p0 or s.neighbours.skin != sims[0].neighbours.skin:
                raise ValueError("members differ in their static numbers")
        n_fluid = np.asarray(
            [int(np.sum(np.asarray(s.particles.tag) == Tag.FLUID)) for s in sims]
        )
        tall = int(np.argmax(n_fluid))
        n_pad = n_fluid[tall] - n_fluid
        nb = sims[0].neighbours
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
        nb = dataclasses.replace(nb, rows=fluid.row_counts(tag)[1])
        mesh = mesh_for(len(heights), devices)
        body = int(ref.bodies.x.shape[0]) - 1
        out = cls(
            cfg=cfg,
            heights=heights,
            sims=sims,
            states=shard(stack(states), mesh),
            params=p0,
            neighbours=nb,
            tag=tag,
            body=body,
            n_pad=n_pad,
            pad_spacing=spacing,
            capacity=float(capacity),
            mesh=mesh,
            extra_capacity=extra_capacity,
        )
        out.allocate()
        return out

    @property
    def size(self) -> int:
        return len(self.heights)

    @property
    def n_particles(self) -> int:
        return int(self.tag.shape[0])

    def allocate(self) -> None:
        """Allocate the batch's list: on the member that needs the widest
        rows, with ``extra_capacity`` more, repeated over the batch."""
        widths = []
        for b in range(self.size):
            x = self.states.particles.x[b]
            widths.append(int(self.neighbours.allocate(x).idx.shape[1]))
        dense = int(np.argmax(widths))
        nbr = self.neighbours.allocate(
            self.states.particles.x[dense], self.extra_capacity
        )
        self.nbr = shard(broadcast(nbr, self.size), self.mesh)

    def chunk_fn(self, rebuild: str = "any", rebuild_every: int = 8, trigger=0.6):
        key = (rebuild, rebuild_every, trigger)
        cache = self.__dict__.setdefault("_chunks", {})
        if key not in cache:
            cache[key] = make_chunk(
                self.params,
                self.neighbours,
                self.tag,
                self.body,
                rebuild,
                rebuild_every,
                trigger,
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
        checking after each chunk each member's list overflow (then the
        chunk is re-run with a wider list) and error flags (then a
        RuntimeError names the members, unless ``stop_on_error`` is False)."""
        t0 = time.perf_counter()
        compile_s = 0.0
        traces = []
        done, rebuilds = 0, 0
        while done < n_steps:
            length = min(chunk_steps, n_steps - done)
            chunk = self.chunk_fn(rebuild, rebuild_every, trigger)
            for tries in range(7):
                if not traces and tries == 0:
                    tc = time.perf_counter()
                    chunk.lower(self.states, self.nbr, length).compile()
                    compile_s = time.perf_counter() - tc
                states, nbr, trace = chunk(self.states, self.nbr, length)
                over = np.asarray(nbr.did_buffer_overflow)
                if not over.any():
                    break
                self.extra_capacity += max(4, int(self.nbr.idx.shape[-1]) // 4)
                self.reallocations += 1
                self.allocate()
            else:
                raise RuntimeError(
                    f"members {np.nonzero(over)[0].tolist()} kept overflowing the neighbour list"
                )
            err = np.asarray(states.error)
            if stop_on_error and err.any():
                bad = np.nonzero(err)[0]
                flags = [repr(Error(int(err[b]))) for b in bad]
                raise RuntimeError(
                    f"members {bad.tolist()} (h0 = {self.heights[bad].tolist()} m) raised "
                    f"{flags} by step {done + length}"
                )
            self.states, self.nbr = states, nbr
            traces.append(jax.device_get(trace))
            rebuilds += int(np.sum(traces[-1]["rebuilt"]))
            done += length
        wall = time.perf_counter() - t0
        force = np.concatenate([t["force"] for t in traces]).swapaxes(0, 1)
        load = np.concatenate([t["load"] for t in traces]).swapaxes(0, 1)
        s = jax.device_get(self.states)
        k = self.body
        failed = np.asarray(s.bearings.failed_step[:, k])
        return BatchResult(
            heights=self.heights,
            force=force,
            load=load,
            peak_uplift=np.asarray(s.bearings.peak_uplift[:, k]),
            peak_horizontal=np.asarray(s.bearings.peak_horizontal[:, k]),
            held=np.asarray(s.bearings.held[:, k]),
            failed_time=np.where(failed >= 0, failed * self.params.dt, np.nan),
            weight=np.asarray(s.bodies.mass[:, k]) * self.cfg.physics.g,
            error=np.asarray(s.error),
            wall_s=wall,
            compile_s=compile_s,
            rebuilds=rebuilds,
            steps=done,
            reallocations=self.reallocations,
        )

    def positions(self, b: int) -> np.ndarray:
        """(N_b, d) member b's positions without its INACTIVE rows, m, in the
        row order of its own (unpadded) simulation."""
        x = np.asarray(self.states.particles.x[b])
        return x[np.asarray(self.states.particles.tag[b]) != Tag.INACTIVE]


def separate_run(sim, n_steps: int, chunk_steps: int = 200) -> dict:
    """The reference for one member: the ordinary solver (``fluid.make_step``
    with its in-step list updates, one jitted ``lax.scan`` per chunk) from
    ``sim.state`` for ``n_steps``. Returns x (N, d) m, peak_uplift N, load
    (T, 3) N, wall_s s (its own compilation included), compile_s, error
    flags, x_at {step: (N, d) positions after each chunk}."""
    t0 = time.perf_counter()
    step = fluid.make_step(sim.params, sim.neighbours, sim.particles.tag)
    body = int(sim.state.bodies.x.shape[0]) - 1
    nbr = sim.neighbours.allocate(sim.state.particles.x, 8)

    def one(carry, _):
        s, n = step(*carry)
        return (s, n), s.bearings.load[body]

    @jax.jit
    def chunk(state, nbr, length_marker):
        return lax.scan(one, (state, nbr), None, length=length_marker.shape[0])

    state, loads, done, x_at, compile_s = sim.state, [], 0, {}, 0.0
    while done < n_steps:
        length = min(chunk_steps, n_steps - done)
        if done == 0:
            tc = time.perf_counter()
            chunk.lower(state, nbr, jnp.zeros(length)).compile()
            compile_s = time.perf_counter() - tc
        (new, new_nbr), load = chunk(state, nbr, jnp.zeros(length))
        if bool(new_nbr.did_buffer_overflow):
            nbr = sim.neighbours.allocate(state.particles.x, 8 + nbr.idx.shape[1] // 2)
            continue
        state, nbr = new, new_nbr
        loads.append(np.asarray(load))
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
