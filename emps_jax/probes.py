"""Pressure probes and body loads at the step rate, not the frame rate.

A case declares sensors as ``[[output.probes]]`` (a point, a radius and a
kind); at every step the engine records, beside the bodies' loads, each
sensor's pressure: the mean over the fluid and wall particles within its
radius (kind "mean", the frames' ``analysis.probe_pressure`` evaluated inside
the step), a Shepard interpolation of the fluid particles alone (kind
"shepard"), or the same interpolation of the wall particles' pressure (kind
"wall": what a flush-mounted transducer reads, the pressure E-MPS gives the
wall, which is what pushes back on the fluid). The host then
averages blocks of ``output.probe_dt`` (one step by default) and the run
file keeps them under ``probes/`` (``io`` module docstring), so a 0.1 ms
impact is seen even when frames are 10 ms apart.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from .config import PROBE_KINDS, Config
from .state import State, Tag


@dataclasses.dataclass(frozen=True)
class ProbeSet:
    """The sensors of a run: names (P,), points (P, d) m, radii (P,) m,
    kinds (P,) (``config.PROBE_KINDS``), and ``every``: steps averaged into
    one sample."""

    names: tuple[str, ...]
    points: np.ndarray
    radii: np.ndarray
    kinds: tuple[str, ...]
    every: int

    @property
    def codes(self) -> np.ndarray:
        """Each sensor's kind as its index in ``config.PROBE_KINDS``, (P,)."""
        return np.array([PROBE_KINDS.index(k) for k in self.kinds], np.int32)

    @classmethod
    def of(cls, cfg: Config, dt: float) -> ProbeSet:
        """The sensors of ``cfg.output`` (radius 0: 1.5 l0 for "mean", 2 l0
        for "shepard" and "wall"), sampled every ``output.probe_dt`` (0:
        every step of ``dt`` s)."""
        out, l0, dim = cfg.output, cfg.numerics.l0, cfg.scene.dim
        names = tuple(p.name or f"probe{k}" for k, p in enumerate(out.probes))
        points = np.array([p.point for p in out.probes], float).reshape(-1, dim)
        kinds = tuple(p.kind for p in out.probes)
        default = np.array([1.5 * l0 if k == "mean" else 2.0 * l0 for k in kinds])
        radii = np.array([p.radius for p in out.probes], float)
        radii = np.where(radii > 0, radii, default)
        every = max(1, round(out.probe_dt / dt)) if out.probe_dt > 0 else 1
        return cls(names, points, radii, kinds, every)

    @classmethod
    def none(cls, dim: int) -> ProbeSet:
        """No sensors (the bodies' loads are still recorded), every step."""
        return cls((), np.zeros((0, dim)), np.zeros(0), (), 1)

    def recorder(self, counted=None, total=None):
        """``record(state) -> dict`` for ``rollout.make_chunk``'s
        ``record_step``: "step" (), "pressure" (P,) Pa, and the bodies'
        "force", "torque" (13)(14) and "pressure_force" (B, 3). Across
        slabs (``sharded.py``): ``counted(tag)`` marks the rows not to count
        INACTIVE and ``total`` sums the sensors' sums over the devices."""
        points, radii = jnp.asarray(self.points), jnp.asarray(self.radii)
        codes = jnp.asarray(self.codes)

        def record(s: State) -> dict:
            pt = s.particles
            out = {
                "step": s.step,
                "force": s.force,
                "torque": s.torque,
                "pressure_force": s.pressure_force,
            }
            if len(self.names):
                tag = pt.tag if counted is None else counted(pt.tag)
                sums = sensor_sums(
                    pt.x, tag, pt.p, points.astype(pt.x.dtype), radii, codes
                )
                if total is not None:
                    sums = tuple(total(a) for a in sums)
                out["pressure"] = sensor_ratio(*sums)
            return out

        return record


def sensor_pressures(x, tag, p, points, radii, codes=None):
    """Each sensor's pressure, (P,) Pa; 0 where no particle is in reach (a
    dry sensor). x (N, d), tag (N,), p (N,); points (P, d), radii (P,) m;
    codes (P,) int, the kinds as indices in ``config.PROBE_KINDS`` (None: all
    "mean").

    A "mean" sensor averages the fluid and wall particles within its radius
    R with equal weights; a "shepard" sensor weights the fluid particles
    alone by (1 - r^2/R^2)^3 and divides by the sum of the weights; a "wall"
    sensor does the same with the wall particles alone."""
    return sensor_ratio(*sensor_sums(x, tag, p, points, radii, codes))


def sensor_sums(x, tag, p, points, radii, codes=None):
    """The two sums of ``sensor_pressures``: sum of w P and sum of w, each
    (P,), over the particles given (slabs add theirs before the ratio)."""
    if codes is None:
        codes = jnp.zeros(points.shape[0], jnp.int32)
    fluid, wall = tag == Tag.FLUID, tag == Tag.WALL
    d2 = jnp.sum((x[None, :, :] - points[:, None, :]) ** 2, axis=2)  # (P, N)
    q2 = d2 / (radii * radii)[:, None]
    mean = (codes == PROBE_KINDS.index("mean"))[:, None]
    shepard = (codes == PROBE_KINDS.index("shepard"))[:, None]
    # which particles a sensor counts, and how it weights them
    counted = jnp.where(mean, fluid | wall, jnp.where(shepard, fluid, wall))
    shape = jnp.where(
        mean, jnp.where(q2 < 1.0, 1.0, 0.0), jnp.clip(1.0 - q2, 0.0, None) ** 3
    )
    weight = jnp.where(counted, shape, 0.0)
    # masked, not multiplied: 0 * inf would spoil every sensor
    total = jnp.sum(jnp.where(weight > 0, weight * p[None, :], 0.0), axis=1)
    return total, jnp.sum(weight, axis=1)


def sensor_ratio(total, total_weight):
    """sum w P / sum w, 0 where nothing is in reach, (P,) Pa."""
    safe = jnp.where(total_weight > 0, total_weight, 1.0)
    return jnp.where(total_weight > 0, total / safe, 0.0)


class Sampler:
    """Host side: per-step records (leading axes frames, steps) -> samples,
    each the mean of ``every`` consecutive steps ("step": the last of
    them); a block cut by the end of a chunk is completed by the next."""

    def __init__(self, every: int):
        self.every = every
        self._held: dict | None = None

    def __call__(self, steps: dict) -> dict:
        flat = {k: _flat(np.asarray(v)) for k, v in steps.items()}
        if self._held is not None:
            flat = {k: np.concatenate([self._held[k], v]) for k, v in flat.items()}
        n = len(flat["step"]) // self.every * self.every
        self._held = {k: v[n:] for k, v in flat.items()}
        out = {}
        for k, v in flat.items():
            blocks = v[:n].reshape(n // self.every, self.every, *v.shape[1:])
            out[k] = blocks[:, -1] if k == "step" else blocks.mean(axis=1)
        return out


def _flat(a: np.ndarray) -> np.ndarray:
    """(frames, steps, ...) -> (frames * steps, ...), empty trailing axes too."""
    return a.reshape(a.shape[0] * a.shape[1], *a.shape[2:])
