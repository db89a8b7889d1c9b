"""One rollout engine: a chunk factory whose policies are arguments, and one
host driver that owns overflow and errors.

``make_chunk`` returns a pure, jittable ``chunk(params, state, nbr, count)``
that advances ``frames`` frames of ``save_every`` steps in nested
``lax.scan``s, recording what ``record_step`` takes of every step and
``record_frame`` of every frame end. Its policies:

* ``rebuild``: "frame" rebuilds the neighbour list at the start of every
  frame (so a run restarted from a saved frame continues exactly as an
  uninterrupted one); "moved" at the chunk's start and before any step once
  a particle (in any member of a batch) has moved ``trigger`` * skin / 2
  since the last build, in one ``lax.cond`` (under ``vmap`` jax-md's own
  conditional rebuild would run in every step); "none": the step's own
  Verlet updates only.
* ``remat``: "none", "frame" (``jax.checkpoint`` around each frame: reverse
  mode stores one state per frame and recomputes its steps) or "step" (each
  step inside a frame too: one step's residuals at a time).
* ``batched``: params, state and list carry a leading member axis and the
  step and rebuild are ``vmap``ped over it.
* ``after_step(params, state) -> state``: applied after every step (the
  settling's damping, a design study's detaching of bookkeeping).

``drive`` runs a chunk on the host to a frame count: after each call it reads
the list's overflow bit (any member): on overflow the list is reallocated
wider and the chunk re-run from its start, so no frame is ever computed with
a truncated list; after ``max_reallocations`` it gives up with a
``SimulationError``. Error flags raised inside the step (NaN, escape,
runaway, stale list) stop the run with a ``SimulationError`` whose message
``explain`` writes, after the frames before the error are handed over.

``Simulation.run``, its settling, the wave batch, the design rollouts and
the reference runs of the tests are all calls to these two functions.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax_md import partition

from . import build, config, fluid, io
from .config import Config
from .neighbours import NeighborList, Neighbours, overflowed
from .params import Params, Static
from .probes import ProbeSet, Sampler
from .state import Error, State, Tag

REBUILDS = ("frame", "moved", "none")
REMATS = ("none", "frame", "step")


class SimulationError(RuntimeError):
    """The run became unphysical; the message says when, what and what to change."""


def make_chunk(
    step: fluid.StepFn,
    neighbours: Neighbours,
    frames: int,
    save_every: int,
    record_step: Callable | None = None,
    record_frame: Callable | None = None,
    after_step: Callable | None = None,
    rebuild: str = "frame",
    trigger: float = 0.6,
    remat: str = "none",
    batched: bool = False,
    detach_list: bool = False,
):
    """A pure ``chunk(params, state, nbr, count=None) -> (state, nbr, out)``.

    Advances ``frames`` frames of ``save_every`` steps; with ``count`` (a
    traced int) only the first ``count`` frames step, the rest repeat the
    last state (one compiled chunk serves a shorter last chunk).
    out["steps"]: ``record_step(state)`` of every step, leading axes
    (frames, save_every); out["frames"]: ``record_frame(state, steps)`` at
    every frame end, ``steps`` being that frame's step records (leading
    axis frames); out["error"]: (frames,) the error flags at each frame end
    ((frames, B) batched). detach_list: the list is built from
    ``lax.stop_gradient`` positions (indices carry no gradient). See the
    module docstring for the policies.
    """
    if rebuild not in REBUILDS:
        raise ValueError(f"rebuild must be one of {REBUILDS}, got {rebuild!r}")
    if remat not in REMATS:
        raise ValueError(f"remat must be one of {REMATS}, got {remat!r}")
    record_step = record_step or (lambda s: ())
    record_frame = record_frame or (lambda s, steps: ())
    after_step = after_step or (lambda p, s: s)
    limit2 = (trigger * 0.5 * neighbours.skin) ** 2

    def detached(x):
        return lax.stop_gradient(x) if detach_list else x

    def rebuild_one(x, nbr):
        return neighbours.rebuild(detached(x), nbr)

    def moved_one(state, nbr):
        pt = state.particles
        moved = neighbours.moved2(detached(pt.x), nbr)
        return jnp.max(jnp.where(pt.tag != Tag.INACTIVE, moved, 0.0))

    def step_one(params, state, nbr):
        state, nbr = step(params, state, nbr)
        return after_step(params, state), nbr

    vstep, vrebuild, vmoved = step_one, rebuild_one, moved_one
    if batched:
        vstep, vrebuild, vmoved = map(jax.vmap, (step_one, rebuild_one, moved_one))

    def chunk(params: Params, state: State, nbr: NeighborList, count=None):
        def one_step(carry, first):
            state, nbr = carry
            if rebuild == "moved":
                need = first | jnp.any(vmoved(state, nbr) > limit2)
                nbr = lax.cond(need, vrebuild, lambda x, n: n, state.particles.x, nbr)
            state, nbr = vstep(params, state, nbr)
            return (state, nbr), record_step(state)

        if remat == "step":
            one_step = jax.checkpoint(one_step, prevent_cse=False)

        # Under checkpointing with a rebuild per frame, the list is not
        # carried from frame to frame: each frame rebuilds it from the
        # chunk's list (its capacity and sticky overflow code), so reverse
        # mode stores one state per frame and no list (one list per frame
        # was 19 MB of 57 at 2000 steps of the design case).
        lean = rebuild == "frame" and remat != "none"

        def with_code(code):
            return nbr.set(error=partition.PartitionError(code))

        def advance_frame(carry, k):
            state, nbr_or_code = carry
            if lean:
                nbr_k = vrebuild(state.particles.x, with_code(nbr_or_code))
            elif rebuild == "frame":
                nbr_k = vrebuild(state.particles.x, nbr_or_code)
            else:
                nbr_k = nbr_or_code
            firsts = (jnp.arange(save_every) == 0) & (k == 0)
            (state, nbr_k), steps = lax.scan(one_step, (state, nbr_k), firsts)
            return (state, nbr_k.error.code if lean else nbr_k), steps

        if remat in ("frame", "step"):
            advance_frame = jax.checkpoint(advance_frame, prevent_cse=False)

        carry0 = (state, nbr.error.code if lean else nbr)
        empty = jax.eval_shape(lambda c: advance_frame(c, 0)[1], carry0)

        def skip(carry, k):
            zeros = jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), empty)
            return carry, zeros

        def one_frame(carry, k):
            if count is None:
                carry, steps = advance_frame(carry, k)
            else:
                carry, steps = lax.cond(k < count, advance_frame, skip, carry, k)
            out = {
                "steps": steps,
                "frames": record_frame(carry[0], steps),
                "error": carry[0].error,
            }
            return carry, out

        (state, last), out = lax.scan(one_frame, carry0, jnp.arange(frames))
        if lean:  # the list of the final positions, as the next frame builds it
            last = vrebuild(state.particles.x, with_code(last))
        return state, last, out

    return chunk


@dataclasses.dataclass
class DriveStats:
    """What ``drive`` did: frames advanced, seconds in chunk calls (with
    their first compilation), reallocations of the list."""

    frames: int = 0
    compute_s: float = 0.0
    reallocations: int = 0


def drive(
    chunk,
    params: Params,
    state: State,
    nbr: NeighborList,
    n_frames: int,
    frames_per_call: int,
    allocate: Callable[[State, int], NeighborList],
    on_output: Callable[[dict], None] | None = None,
    explain: Callable[[dict, int], str] | None = None,
    extra_capacity: int = 0,
    max_reallocations: int = 6,
    time_of: Callable[[State], float] = lambda s: float("nan"),
    progress: Callable[[int], None] | None = None,
    stop_on_error: bool = True,
    explain_overflow: Callable[[object, NeighborList], str] | None = None,
):
    """Advance ``n_frames`` frames with the jitted ``chunk`` (``make_chunk``),
    ``frames_per_call`` at a time (the last call steps only the frames left).

    allocate(state, extra_capacity) -> a list for ``state`` with that much
    more room (its leading member axis too, when batched). on_output(out):
    the host copy of each call's records (NumPy, leading axis: the frames
    it advanced, up to the first with an error). explain(out, k): the
    message for an error first seen at frame k of ``out`` (default: the
    flags); with ``stop_on_error`` False errors are left in the state and
    every frame is handed over. explain_overflow(state, nbr): what ran
    out of room, for the message when reallocating stops helping (default:
    the neighbour list and its width). Returns (state, nbr, DriveStats,
    extra_capacity).
    """
    stats = DriveStats()
    while stats.frames < n_frames:
        count = min(frames_per_call, n_frames - stats.frames)
        tries = 0
        while True:
            t0 = time.perf_counter()
            new, new_nbr, out = chunk(params, state, nbr, count)
            out = jax.device_get(out)
            stats.compute_s += time.perf_counter() - t0
            if not overflowed(new_nbr):
                break
            tries += 1
            if tries > max_reallocations:
                what = (
                    explain_overflow(new, new_nbr)
                    if explain_overflow
                    else f"the neighbour list (width {nbr.idx.shape[-1]})"
                )
                raise SimulationError(
                    f"{what} kept overflowing near t = {time_of(state):.4g} s "
                    f"after {tries - 1} reallocations: particles are clustering; "
                    "lower numerics.dt or raise numerics.capacity_multiplier"
                )
            extra_capacity += max(4, nbr.idx.shape[-1] // 4)
            stats.reallocations += 1
            nbr = allocate(state, extra_capacity)
        out = _head(out, count)
        errors = np.asarray(out["error"]).reshape(count, -1)
        bad = np.nonzero(np.any(errors != 0, axis=1))[0] if stop_on_error else []
        bad = np.asarray(bad, int)
        keep = int(bad[0]) if bad.size else count
        if on_output is not None and keep > 0:
            on_output(_head(out, keep))
        if bad.size:
            k = int(bad[0])
            message = explain(out, k) if explain else _flags_message(errors[k])
            raise SimulationError(message)
        state, nbr = new, new_nbr
        stats.frames += count
        if progress is not None:
            progress(count)
    return state, nbr, stats, extra_capacity


def _head(tree, n: int):
    """The first n entries of every leaf's leading axis."""
    return jax.tree.map(lambda a: a[:n], tree)


def _flags_message(errors) -> str:
    flags = [repr(Error(int(e))) for e in np.atleast_1d(errors)]
    bad = [k for k, e in enumerate(np.atleast_1d(errors)) if e]
    return f"members {bad} raised {flags}"


def frame_of(s: State, loads=None) -> io.Frame:
    """The saved fields of a state (``io.Frame``). ``loads``: (F, N) of the
    bodies averaged over the steps since the last frame (default: those of
    the last step)."""
    pt, b, br = s.particles, s.bodies, s.bearings
    force, torque = loads if loads is not None else (s.force, s.torque)
    return io.Frame(
        x=pt.x,
        v=pt.v,
        p=pt.p,
        n=pt.n,
        tag=pt.tag,
        dropped=s.dropped,
        step=s.step,
        error=s.error,
        error_step=s.error_step,
        body_x=b.x,
        body_q=b.q,
        body_v=b.v,
        body_omega=b.omega,
        body_force=force,
        body_torque=torque,
        body_held=br.held,
        body_failed_step=br.failed_step,
        body_peak_uplift=br.peak_uplift,
        body_peak_horizontal=br.peak_horizontal,
        body_load=br.load,
        diffused=pt.diffused,
    )


def _mean_loads(state: State, steps: dict):
    return frame_of(state, (steps["force"].mean(0), steps["torque"].mean(0)))


@dataclasses.dataclass
class Simulation:
    """A configured scene ready to run. Build with ``Simulation.from_config``
    (or ``from_run`` to continue a run file).

    cfg: the case.  static, params, state, neighbours: ``build.build``'s.
    particles: the host-side scene (tags, bodies, domain).  timing: dt,
    frames, c.  nbr: the current list (None: allocated on the first run).
    """

    cfg: Config
    static: Static
    params: Params
    state: State
    neighbours: Neighbours
    particles: object
    timing: build.Timing
    nbr: NeighborList | None = None
    extra_capacity: int = 0
    reallocations: int = 0
    settled: bool = False
    restored: bool = False  # from a frame without the diffused part of n

    @classmethod
    def from_config(cls, cfg: Config, dt: float | None = None) -> Simulation:
        """``build.build(cfg, dt)`` as a simulation."""
        asm = build.build(cfg, dt)
        return cls(
            cfg,
            asm.static,
            asm.params,
            asm.state,
            asm.neighbours,
            asm.scene,
            asm.timing,
        )

    @classmethod
    def from_run(cls, path, overrides=()) -> Simulation:
        """Continue the run file ``path`` from its last frame: its stored
        configuration (with ``section.key=value`` ``overrides``, e.g. a
        later ``time.t_end``) rebuilt, the state of that frame restored."""
        with io.Run.open(path) as run:
            cfg = run.config
            if overrides:
                data = config.apply_overrides(config.to_dict(cfg), overrides)
                cfg = config.from_dict(data, name=data.pop("name", cfg.name))
            if run.n_frames == 0:
                raise io.RunFileError(f"{path} has no frame to restart from")
            sim = cls.from_config(cfg)
            if not np.array_equal(run.tag, sim.particles.tag):
                raise io.RunFileError(
                    f"{path}: its particles do not match its configuration"
                )
            sim.restore(run.frame(run.n_frames - 1))
        return sim

    @property
    def dt(self) -> float:
        return self.timing.dt

    @property
    def save_every(self) -> int:
        return self.timing.save_every

    @property
    def n_frames(self) -> int:
        return self.timing.n_frames

    @property
    def n_particles(self) -> int:
        return int(self.particles.x.shape[0])

    @property
    def frame_index(self) -> int:
        return int(self.state.step) // self.save_every

    def time_of(self, step) -> float:
        return float(step) * self.dt

    def restore(self, frame: io.Frame) -> None:
        """Continue from a saved frame (``io.Frame``, no leading axis)."""
        s = self.state
        pt = s.particles.replace(
            **{
                k: jnp.asarray(getattr(frame, k), getattr(s.particles, k).dtype)
                for k in ("x", "v", "p", "n")
            },
            tag=jnp.asarray(frame.tag, jnp.int8),
        )
        # a stabilised run's diffused part of n: the frame's, or (files
        # without it) recovered at the next run from n and (9)
        restored = pt.diffused is not None and frame.diffused is None
        if pt.diffused is not None and frame.diffused is not None:
            pt = pt.replace(diffused=jnp.asarray(frame.diffused, pt.diffused.dtype))
        f = s.bodies.x.dtype
        bodies = dataclasses.replace(
            s.bodies,
            **{
                k: jnp.asarray(getattr(frame, f"body_{k}"), f)
                for k in ("x", "q", "v", "omega")
            },
        )
        br = s.bearings
        bearings = dataclasses.replace(
            br,
            held=jnp.asarray(frame.body_held, bool),
            failed_step=jnp.asarray(frame.body_failed_step, jnp.int32),
            peak_uplift=jnp.asarray(frame.body_peak_uplift, f),
            peak_horizontal=jnp.asarray(frame.body_peak_horizontal, f),
            load=jnp.asarray(frame.body_load, f).reshape(br.load.shape),
        )
        self.state = s.replace(
            particles=pt,
            step=jnp.asarray(frame.step, jnp.int32),
            dropped=jnp.asarray(frame.dropped, jnp.int32),
            bodies=bodies,
            bearings=bearings,
        )
        self.nbr = None
        self.settled = True
        self.restored = restored

    @functools.cached_property
    def probes(self) -> ProbeSet:
        """The case's pressure sensors and probe rate (``[[output.probes]]``)."""
        return ProbeSet.of(self.cfg, self.dt)

    def allocate(self, state: State, extra: int) -> NeighborList:
        return self.neighbours.allocate(state.particles.x, extra)

    def _chunk(self):
        if getattr(self, "_chunk_fn", None) is None:
            step = fluid.make_step(self.static, self.neighbours)
            self._chunk_fn = jax.jit(
                make_chunk(
                    step,
                    self.neighbours,
                    self.cfg.time.frames_per_chunk,
                    self.save_every,
                    record_step=self.probes.recorder(),
                    record_frame=_mean_loads,
                )
            )
        return self._chunk_fn

    def _drive(self, chunk, params, n_frames, frames_per_call, **kw):
        if self.nbr is None:
            self.nbr = self.allocate(self.state, self.extra_capacity)
        state, nbr, stats, self.extra_capacity = drive(
            chunk,
            params,
            self.state,
            self.nbr,
            n_frames,
            frames_per_call,
            self.allocate,
            extra_capacity=self.extra_capacity,
            time_of=lambda s: self.time_of(s.step),
            **kw,
        )
        self.reallocations += stats.reallocations
        return state, nbr, stats

    def run(
        self,
        on_frames: Callable[[io.Frame], None] | None = None,
        progress: bool = True,
        on_probes: Callable[[dict], None] | None = None,
        engine=None,
    ) -> dict:
        """Advance to t_end, handing each chunk's frames (an ``io.Frame`` of
        host NumPy arrays, leading axis F) to ``on_frames`` and its probe
        samples (``probes.Sampler``: "step" (T,), "pressure" (T, P) Pa with
        sensors, the bodies' "force", "torque", "pressure_force" (T, B, 3))
        to ``on_probes``. ``engine``: what advances the run after the
        settling and frame 0 (None: ``drive`` on one device;
        ``sharded.Slabs(n)``: across n devices). Returns run statistics."""
        if self.nbr is None:
            self.nbr = self.allocate(self.state, self.extra_capacity)
        if int(self.state.step) == 0 and self.cfg.time.settle > 0 and not self.settled:
            self.settle()
        pt = self.state.particles
        if int(self.state.step) == 0:
            # jitted: run op by op, its hundred small programs compiled for 3 s
            with_pressure = jax.jit(fluid.with_pressure, static_argnums=0)
            pt = with_pressure(self.static, self.params, pt, self.nbr)
            self.state = self.state.replace(particles=pt)
            if on_frames is not None:
                first = jax.device_get(frame_of(self.state))
                on_frames(jax.tree.map(lambda a: np.asarray(a)[None], first))
        elif pt.diffused is not None and self.restored:
            # a file without frames/diffused: n - (9) at the frame's
            # positions (the frame's n* moved by one predictor step)
            recover = jax.jit(fluid.with_diffused, static_argnums=0)
            pt = recover(self.static, self.params, pt, self.nbr)
            self.state = self.state.replace(particles=pt)
        self.restored = False
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(
                total=self.n_frames, initial=self.frame_index, unit="frame", leave=False
            )
        t_start, step0 = time.perf_counter(), int(self.state.step)
        try:
            if engine is not None:
                return engine.advance(self, on_frames, on_probes, bar, t_start)
            self.state, self.nbr, stats = self._drive(
                self._chunk(),
                self.params,
                self.n_frames - self.frame_index,
                self.cfg.time.frames_per_chunk,
                on_output=self._outputs(on_frames, on_probes),
                explain=lambda o, k: self._explain(o["frames"], k),
                progress=None if bar is None else bar.update,
            )
        finally:
            if bar is not None:
                bar.close()
        return self.run_stats(step0, t_start, stats, int(self.nbr.idx.shape[1]))

    def run_stats(self, step0: int, t_start: float, stats, width: int) -> dict:
        """``run``'s statistics of the steps since ``step0``, begun at
        ``t_start`` (perf_counter), from the drive's ``stats``; ``width``:
        the list's capacity."""
        wall = time.perf_counter() - t_start
        steps = int(self.state.step) - step0
        return {
            "steps": steps,
            "wall_s": wall,
            "compute_s": stats.compute_s,
            "particle_steps_per_s": self.n_particles * steps / wall
            if wall > 0
            else 0.0,
            "reallocations": self.reallocations,
            "rebuilds": int(self.state.rebuilds),
            "neighbour_capacity": width,
        }

    def _outputs(self, on_frames, on_probes):
        """The driver's ``on_output``: frames to on_frames, step records
        (sampled) to on_probes."""
        sampler = Sampler(self.probes.every)

        def handle(out):
            if on_frames is not None:
                on_frames(out["frames"])
            if on_probes is not None:
                on_probes(sampler(out["steps"]))

        return handle

    def settle(self) -> None:
        """Damped relaxation before t = 0: ``time.settle`` seconds of steps
        after each of which the fluid velocities lose ``time.settle_damping``
        of themselves, with every body held; then the clock, the bodies'
        bearings and their peak loads are reset to the initial ones. The
        list is rebuilt every ``save_every`` steps as in a run, and an
        overflow is re-run with a wider list by the same driver."""
        tm = self.cfg.time
        n_frames = max(1, round(tm.settle / (self.save_every * self.dt)))
        fluid_rows = jnp.asarray(self.particles.tag == Tag.FLUID)[:, None]
        damping = tm.settle_damping

        def damped(params, state):
            pt = state.particles
            v = jnp.where(fluid_rows, pt.v * (1.0 - damping), pt.v)
            return state.replace(particles=pt.replace(v=v))

        chunk = jax.jit(
            make_chunk(
                fluid.make_step(self.static, self.neighbours),
                self.neighbours,
                1,
                self.save_every,
                after_step=damped,
            )
        )
        start = self.state
        held = dataclasses.replace(
            start.bearings, held=jnp.ones_like(start.bearings.held)
        )
        self.state = start.replace(bearings=held)

        def unphysical(out, k):
            flags = Error(int(np.asarray(out["error"])[k]))
            return (
                "the damped settling before t = 0 became unphysical "
                f"(error flags {flags!r}): lower the time step or time.settle_damping"
            )

        state, _, _ = self._drive(chunk, self.params, n_frames, 1, explain=unphysical)
        self.state = state.replace(
            step=start.step,
            bearings=start.bearings,
            error_step=start.error_step,
            force=start.force,
            torque=start.torque,
            pressure_force=start.pressure_force,
        )
        self.nbr = self.allocate(self.state, self.extra_capacity)
        self.settled = True

    def run_to_arrays(self, progress: bool = False) -> tuple[dict, dict]:
        """Run to t_end keeping every frame in memory: returns (frames, stats),
        frames a dict of the ``io.Frame`` fields with a leading axis F and a
        time axis ``t`` (s)."""
        chunks: list[io.Frame] = []
        stats = self.run(on_frames=chunks.append, progress=progress)
        frames = jax.tree.map(lambda *a: np.concatenate(a), *chunks).as_dict()
        frames["t"] = frames["step"] * self.dt
        return frames, stats

    def run_steps(self, n_steps: int) -> State:
        """Advance ``n_steps`` from the current state one jitted step at a
        time, the list rebuilt at each frame start as in ``run`` (the
        reference that tests compare the chunked rollout with). The
        simulation's own state is left as it was."""
        step = jax.jit(fluid.make_step(self.static, self.neighbours))
        rebuild = jax.jit(self.neighbours.rebuild)
        state = self.state
        nbr = self.nbr or self.allocate(state, self.extra_capacity)
        for _ in range(n_steps):
            if int(state.step) % self.save_every == 0:
                nbr = rebuild(state.particles.x, nbr)
            state, nbr = step(self.params, state, nbr)
        return state

    def _explain(self, frames: io.Frame, k: int) -> str:
        """Turn the error flags of frame k into advice."""
        flags = Error(int(frames.error[k]))
        t = self.time_of(frames.error_step[k])
        l0, nu = self.static.l0, self.cfg.numerics
        courant = self.timing.c * self.dt / l0
        if nu.dt > 0:
            smaller = f"numerics.dt = {self.dt / 2:.3g}"
        else:
            smaller = f"numerics.courant = {nu.courant / 2:.3g}"
        advice = f"lower the time step (acoustic Courant c dt/l0 = {courant:.3g}; try {smaller})"
        if courant <= nu.max_courant:
            advice += (
                f", lower the Mach number (physics.mach = {self.cfg.physics.mach}; dt follows) "
                f"or refine (numerics.l0 = {l0:g} smaller)"
            )
        v, x = frames.v[k], frames.x[k]
        active = self.particles.tag != Tag.INACTIVE
        runaway = float(self.params.runaway_speed)
        parts = []
        if flags & Error.NAN:
            parts.append("a position, velocity or pressure became NaN")
        if flags & Error.STALE_LIST:
            parts.append(
                "a particle moved more than skin/2 between neighbour-list rebuilds "
                "(in-step rebuilds off): raise numerics.skin or save frames more often"
            )
        if flags & Error.RUNAWAY:
            speed = np.sqrt(np.nansum(v * v, axis=1))
            i = int(np.nanargmax(np.where(active, speed, 0)))
            kind = Tag(self.particles.tag[i]).name.lower()
            limit = f"the runaway speed {runaway:.3g} m/s (numerics.runaway_speed = {nu.runaway_speed} u_max)"
            if speed[i] > runaway:
                parts.append(
                    f"particle {i} ({kind}) reached {speed[i]:.3g} m/s, over {limit}"
                )
            else:  # the frame kept is the state after the step that tripped it
                parts.append(
                    f"a particle went past {limit}; in the frame kept the fastest is "
                    f"particle {i} ({kind}) at {speed[i]:.3g} m/s"
                )
        if flags & Error.ESCAPED:
            lo, hi = self.particles.domain_lo, self.particles.domain_hi
            out = np.nonzero(active & np.any((x < lo) | (x > hi), axis=1))[0]
            where = (
                f"particle {out[0]} at {np.round(x[out[0]], 4).tolist()} m"
                if out.size
                else "a particle"
            )
            parts.append(
                f"{where} left the domain {np.round(lo, 4).tolist()}..{np.round(hi, 4).tolist()} m "
                "(raise scene.headroom if it is a real splash)"
            )
            if nu.on_escape == "drop":
                parts.append(
                    f"{int(frames.dropped[k])} fluid particles had been dropped already, "
                    f"the most numerics.max_dropped = {nu.max_dropped:g} of the fluid "
                    f"allows ({int(self.params.max_dropped)})"
                )
        return (
            f"run stopped at t = {t:.4g} s (step {int(frames.error_step[k])}): "
            + "; ".join(parts)
            + f". To fix: {advice}."
        )
