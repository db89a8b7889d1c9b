"""Rollouts: chunks of nested ``lax.scan`` with host checks between chunks.

A chunk advances ``frames_per_chunk`` frames of ``save_every`` steps each and
returns the frames from the scan. After each chunk the host reads the
neighbour-list overflow bit: on overflow the list is reallocated with more room
and the chunk re-run from its start, so no frame is ever computed with a
truncated list. Errors raised inside the step (NaN, escape, runaway) stop the
run with a ``SimulationError`` after the frames before the error are handed to
the writer. The neighbour list is rebuilt at the start of every frame, so a run
restarted from a saved frame continues exactly as an uninterrupted one.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import fluid, scene
from .config import Config
from .neighbours import NeighborList, Neighbours, builder_for, overflowed
from .state import Error, State, Tag

Frame = dict[str, np.ndarray]


class SimulationError(RuntimeError):
    """The run became unphysical; the message says when, what and what to change."""


@dataclasses.dataclass
class Simulation:
    """A configured scene ready to run. Build with ``Simulation.from_config``."""

    cfg: Config
    particles: scene.SceneParticles
    params: fluid.FluidParams
    neighbours: Neighbours
    save_every: int  # steps per frame
    n_frames: int  # frames from t = 0 to t_end
    state: State
    nbr: NeighborList | None = None
    extra_capacity: int = 0
    reallocations: int = 0
    settled: bool = False

    @classmethod
    def from_config(cls, cfg: Config) -> Simulation:
        if cfg.numerics.dtype == "float64" and not jax.config.jax_enable_x64:
            jax.config.update("jax_enable_x64", True)
        sp = scene.build(cfg)
        params = fluid.make_params(
            cfg, sp.domain_lo, sp.domain_hi, sp.fluid_height, cfg.time.save_dt
        )
        if cfg.scene.hydrostatic_start:
            sp = scene.hydrostatic_start(sp, cfg, params.c)
        cutoff = max(params.re_density, params.re_gradient, params.re_laplacian)
        neighbours = Neighbours(
            cutoff=cutoff,
            skin=cfg.numerics.skin * cfg.numerics.l0,
            origin=sp.domain_lo,
            box=sp.domain_hi - sp.domain_lo,
            capacity_multiplier=cfg.numerics.capacity_multiplier,
            rows=fluid.row_counts(sp.tag)[1],
            builder=builder_for(cfg.numerics.neighbour_builder, len(sp.tag)),
        )
        save_every = round(cfg.time.save_dt / params.dt)
        n_frames = round(cfg.time.t_end / cfg.time.save_dt)
        supports = [(np.nan, np.nan)] * len(cfg.scene.bodies)
        alpha = 1.0
        if cfg.bridge.enabled:
            b = cfg.bridge
            supports.append((b.bearing_capacity, b.shear_capacity))
            alpha = params.dt / (b.filter_time + params.dt)
        state = fluid.initial_state(
            sp,
            sp.densities,
            cfg.numerics.l0,
            jnp.dtype(cfg.numerics.dtype),
            supports,
            cfg.physics.g,
            alpha,
        )
        return cls(cfg, sp, params, neighbours, save_every, n_frames, state)

    def restore(self, frame: dict, step: int) -> None:
        """Continue from a saved frame (x, v, p, n arrays, and body_x, body_q,
        body_v, body_omega, body_held, body_failed_step, body_peak_uplift,
        body_peak_horizontal where there are bodies) taken at ``step``."""
        dtype = self.state.particles.x.dtype
        pt = dataclasses.replace(
            self.state.particles,
            **{k: jnp.asarray(frame[k], dtype) for k in ("x", "v", "p", "n")},
        )
        state = dataclasses.replace(
            self.state, particles=pt, step=jnp.asarray(step, jnp.int32)
        )
        if "body_x" in frame:
            b = state.bodies
            b = dataclasses.replace(
                b,
                **{
                    k: jnp.asarray(frame[f"body_{k}"], b.x.dtype)
                    for k in ("x", "q", "v", "omega")
                },
            )
            state = dataclasses.replace(state, bodies=b)
        if "body_held" in frame:
            br = state.bearings
            br = dataclasses.replace(
                br,
                held=jnp.asarray(frame["body_held"], bool),
                failed_step=jnp.asarray(frame["body_failed_step"], jnp.int32),
                peak_uplift=jnp.asarray(frame["body_peak_uplift"], br.capacity.dtype),
                peak_horizontal=jnp.asarray(
                    frame["body_peak_horizontal"], br.capacity.dtype
                ),
                load=jnp.asarray(frame["body_load"], br.capacity.dtype),
            )
            state = dataclasses.replace(state, bearings=br)
        self.state = state
        self.nbr = None

    @property
    def n_particles(self) -> int:
        return int(self.particles.x.shape[0])

    @property
    def frame_index(self) -> int:
        return int(self.state.step) // self.save_every

    def time_of(self, step) -> float:
        return float(step) * self.params.dt

    def _chunk_fn(self):
        if getattr(self, "_chunk", None) is None:
            self._chunk = self._make_chunk()
        return self._chunk

    def _make_chunk(self):
        step = fluid.make_step(self.params, self.neighbours, self.particles.tag)
        neighbours, save_every, length = (
            self.neighbours,
            self.save_every,
            self.cfg.time.frames_per_chunk,
        )

        def one_step(carry, _):
            state, nbr = step(*carry)
            return (state, nbr), (state.force, state.torque)

        def advance_frame(carry):
            state, nbr = carry
            nbr = neighbours.rebuild(state.particles.x, nbr)
            carry, (force, torque) = lax.scan(
                one_step, (state, nbr), None, length=save_every
            )
            return carry, (force.mean(0), torque.mean(0))

        def chunk(state: State, nbr: NeighborList, count):
            def skip(carry):
                return carry, (carry[0].force, carry[0].torque)

            def one(carry, k):
                carry, loads = lax.cond(k < count, advance_frame, skip, carry)
                frame = _frame(carry[0], loads=loads)
                return carry, frame

            (state, nbr), frames = lax.scan(one, (state, nbr), jnp.arange(length))
            return state, nbr, frames

        return jax.jit(chunk)

    def run(
        self,
        on_frames: Callable[[Frame], None] | None = None,
        progress: bool = True,
    ) -> dict:
        """Advance to t_end, handing each chunk's frames (host NumPy arrays,
        leading axis F) to ``on_frames``. Returns run statistics."""
        chunk = self._chunk_fn()
        length = self.cfg.time.frames_per_chunk
        if self.nbr is None:
            self.nbr = self.neighbours.allocate(
                self.state.particles.x, self.extra_capacity
            )
        if int(self.state.step) == 0 and self.cfg.time.settle > 0 and not self.settled:
            self.settle()
        if int(self.state.step) == 0:
            pt = fluid.with_pressure(self.state.particles, self.nbr, self.params)
            self.state = dataclasses.replace(self.state, particles=pt)
            if on_frames is not None:
                on_frames(jax.device_get(_frame(self.state, 1)))
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(
                total=self.n_frames, initial=self.frame_index, unit="frame", leave=False
            )
        t_compute, steps_done, t_start = 0.0, 0, time.perf_counter()
        try:
            while self.frame_index < self.n_frames:
                count = min(length, self.n_frames - self.frame_index)
                tries = 0
                while True:
                    t0 = time.perf_counter()
                    state, nbr, frames = chunk(self.state, self.nbr, count)
                    frames = jax.device_get(frames)
                    t_compute += time.perf_counter() - t0
                    if not overflowed(nbr):
                        break
                    tries += 1
                    if tries > 6:
                        raise SimulationError(
                            f"the neighbour list kept overflowing near t = "
                            f"{self.time_of(self.state.step):.4g} s after {tries - 1} "
                            f"reallocations (capacity {nbr.idx.shape[1]}): particles are "
                            "clustering; lower numerics.dt or raise numerics.capacity_multiplier"
                        )
                    self.extra_capacity += max(4, self.nbr.idx.shape[1] // 4)
                    self.reallocations += 1
                    self.nbr = self.neighbours.allocate(
                        self.state.particles.x, self.extra_capacity
                    )
                frames = {k: v[:count] for k, v in frames.items()}
                bad = np.nonzero(frames["error"] != 0)[0]
                keep = int(bad[0]) if bad.size else count
                if on_frames is not None and keep > 0:
                    on_frames({k: v[:keep] for k, v in frames.items()})
                if bad.size:
                    raise SimulationError(self._explain(frames, int(bad[0])))
                steps_done += count * self.save_every
                self.state, self.nbr = state, nbr
                if bar is not None:
                    bar.update(count)
        finally:
            if bar is not None:
                bar.close()
        wall = time.perf_counter() - t_start
        return {
            "steps": steps_done,
            "wall_s": wall,
            "compute_s": t_compute,
            "particle_steps_per_s": self.n_particles * steps_done / wall
            if wall > 0
            else 0.0,
            "reallocations": self.reallocations,
            "rebuilds": int(self.state.rebuilds),
            "neighbour_capacity": int(self.nbr.idx.shape[1]),
        }

    def settle(self) -> None:
        """Damped relaxation before t = 0: ``time.settle`` seconds of steps
        after each of which the fluid velocities lose ``time.settle_damping``
        of themselves, with every body held; then the clock, the bodies'
        bearings and their peak loads are reset to the initial ones. The
        neighbour list is rebuilt every ``save_every`` steps as in a run."""
        tm = self.cfg.time
        n_frames = max(1, round(tm.settle / (self.save_every * self.params.dt)))
        step = fluid.make_step(self.params, self.neighbours, self.particles.tag)
        fluid_rows = jnp.asarray(self.particles.tag == Tag.FLUID)[:, None]
        neighbours, save_every = self.neighbours, self.save_every

        def frame_fn(state, nbr, damping):
            def damped(carry, _):
                state, nbr = step(*carry)
                pt = state.particles
                v = jnp.where(fluid_rows, pt.v * (1.0 - damping), pt.v)
                return (
                    dataclasses.replace(state, particles=dataclasses.replace(pt, v=v)),
                    nbr,
                ), None

            nbr = neighbours.rebuild(state.particles.x, nbr)
            return lax.scan(damped, (state, nbr), None, length=save_every)[0]

        frame = jax.jit(frame_fn)

        start = self.state
        held = dataclasses.replace(
            start.bearings, held=jnp.ones_like(start.bearings.held)
        )
        state, nbr = dataclasses.replace(start, bearings=held), self.nbr
        for _ in range(n_frames):
            state, nbr = frame(state, nbr, tm.settle_damping)
            if overflowed(nbr):
                self.extra_capacity += max(4, nbr.idx.shape[1] // 4)
                self.reallocations += 1
                nbr = self.neighbours.allocate(state.particles.x, self.extra_capacity)
        if int(state.error):
            raise SimulationError(
                "the damped settling before t = 0 became unphysical "
                f"(error flags {Error(int(state.error))!r}): lower the time step or time.settle_damping"
            )
        self.state = dataclasses.replace(
            state,
            step=start.step,
            bearings=start.bearings,
            error_step=start.error_step,
            force=start.force,
            torque=start.torque,
        )
        self.nbr = self.neighbours.allocate(self.state.particles.x, self.extra_capacity)
        self.settled = True

    def run_to_arrays(self, progress: bool = False) -> tuple[Frame, dict]:
        """Run to t_end keeping every frame in memory: returns (frames, stats),
        frames with a leading axis F and a time axis ``t`` (s)."""
        chunks: list[Frame] = []
        stats = self.run(on_frames=chunks.append, progress=progress)
        frames = {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}
        frames["t"] = frames["step"] * self.params.dt
        return frames, stats

    def _explain(self, frames: Frame, k: int) -> str:
        """Turn the error flags of frame k into advice."""
        flags = Error(int(frames["error"][k]))
        t = self.time_of(frames["error_step"][k])
        p = self.params
        courant, nu = p.courant, self.cfg.numerics
        if nu.dt > 0:
            smaller = f"numerics.dt = {p.dt / 2:.3g}"
        else:
            smaller = f"numerics.courant = {nu.courant / 2:.3g}"
        advice = f"lower the time step (acoustic Courant c dt/l0 = {courant:.3g}; try {smaller})"
        if courant <= nu.max_courant:
            advice += (
                f", lower the Mach number (physics.mach = {self.cfg.physics.mach}; dt follows) "
                f"or refine (numerics.l0 = {p.l0:g} smaller)"
            )
        v, x = frames["v"][k], frames["x"][k]
        active = self.particles.tag != Tag.INACTIVE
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
            parts.append(
                f"particle {i} ({Tag(self.particles.tag[i]).name.lower()}) reached "
                f"{speed[i]:.3g} m/s, over the runaway speed {p.runaway_speed:.3g} m/s "
                f"(numerics.runaway_speed = {self.cfg.numerics.runaway_speed} u_max)"
            )
        if flags & Error.ESCAPED:
            lo, hi = np.asarray(p.domain_lo), np.asarray(p.domain_hi)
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
        return (
            f"run stopped at t = {t:.4g} s (step {int(frames['error_step'][k])}): "
            + "; ".join(parts)
            + f". To fix: {advice}."
        )


def _frame(s: State, lead: int | None = None, loads=None) -> dict:
    """The saved fields of a state, with a leading frame axis of ``lead``.
    ``loads``: (F, N) of the bodies averaged over the steps since the last
    frame (default: those of the last step)."""
    pt = s.particles
    out = {"x": pt.x, "v": pt.v, "p": pt.p, "n": pt.n, "step": s.step}
    out.update(error=s.error, error_step=s.error_step)
    b, br = s.bodies, s.bearings
    out.update(body_x=b.x, body_q=b.q, body_v=b.v, body_omega=b.omega)
    force, torque = loads if loads is not None else (s.force, s.torque)
    out.update(body_force=force, body_torque=torque)
    out.update(
        body_held=br.held,
        body_failed_step=br.failed_step,
        body_peak_uplift=br.peak_uplift,
        body_peak_horizontal=br.peak_horizontal,
        body_load=br.load,
    )
    if lead is not None:
        out = {k: jnp.broadcast_to(v, (lead, *jnp.shape(v))) for k, v in out.items()}
    return out


def run_steps(sim: Simulation, n_steps: int) -> State:
    """Advance ``n_steps`` one jitted step at a time (reference for tests)."""
    step = jax.jit(fluid.make_step(sim.params, sim.neighbours, sim.particles.tag))
    state, nbr = sim.state, sim.nbr
    if nbr is None:
        nbr = sim.neighbours.allocate(state.particles.x, sim.extra_capacity)
    rebuild = jax.jit(sim.neighbours.rebuild)
    for _ in range(n_steps):
        if int(state.step) % sim.save_every == 0:
            nbr = rebuild(state.particles.x, nbr)
        state, nbr = step(state, nbr)
    return state
