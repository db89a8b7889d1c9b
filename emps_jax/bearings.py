"""Bearings: a body is held until the upward force exceeds its capacity, (16).

F_v is the net upward force on the superstructure, the vertical component of
the F of (13): the fluid's push plus the self-weight (the fluid step applies g
to the body's particles), i.e. the load that the bearings must hold down. The
deck fails when F_v > F_d (whole deck), or, with a shear capacity, when the
horizontal force exceeds it. While held, the body does not move and its F and
N are the bearing reactions with the sign reversed; once failed it stays
failed and moves freely. Everything is traced: ``jnp.where``, no host trips.

The load that (16) compares is F low-passed over ``filter_time`` (an
exponential moving average, alpha = dt / (filter_time + dt) per step; 0: the
raw per-step F). The per-step F of (13) is the momentum change of the body's
particles in one step and carries the pressure noise of E-MPS (spikes over a
few steps, several times the mean), which a real bearing does not feel; the
filter is a modelling choice, stated with every result, and the peaks below
are those of the filtered load.

In 2D all forces are per metre of bridge length (N/m).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax import Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class BearingParams:
    """The bearings of B bodies (constant in a run; a ``Params`` leaf).

    capacity: (B,) F_d, N (inf: never fails in uplift).
    shear_capacity: (B,) N (inf: never fails in shear).
    alpha: () the load filter's weight of the newest F per step,
    ``filter_weight`` (1: no filter).
    """

    capacity: Array
    shear_capacity: Array
    alpha: Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Bearings:
    """The evolving state of B bodies' bearings (a free body has ``held``
    False from the start).

    held: (B,) bool, still on its bearings.
    failed_step: (B,) int32, the step at which (16) first held (-1: not yet).
    peak_uplift: (B,) N, the largest F_v while held (-inf before any step).
    peak_horizontal: (B,) N, the largest |F_h| while held.
    load: (B, 3) N, the filtered F that (16) compares.
    """

    held: Array
    failed_step: Array
    peak_uplift: Array
    peak_horizontal: Array
    load: Array

    @classmethod
    def create(cls, held, dtype=jnp.float64, load=None) -> Bearings:
        """Bearings at the start of a run. ``load``: (B, 3) the filter's
        starting value (default zero; the self-weight is the natural start
        for a deck at rest)."""
        held = jnp.asarray(held, bool)
        nb = held.shape[0]
        return cls(
            held=held,
            failed_step=jnp.full((nb,), -1, jnp.int32),
            peak_uplift=jnp.full((nb,), -jnp.inf, dtype),
            peak_horizontal=jnp.zeros((nb,), dtype),
            load=jnp.zeros((nb, 3), dtype)
            if load is None
            else jnp.asarray(load, dtype),
        )


def filter_weight(dt, filter_time):
    """alpha = dt / (filter_time + dt): the exponential filter's weight of
    the newest load per step (filter_time 0: 1, the raw load)."""
    return dt / (filter_time + dt)


def low_pass(load, force, alpha):
    """One step of the load filter: load + alpha (F - load)."""
    return load + alpha * (force - load)


def vertical_and_horizontal(force: Array, dim: int) -> tuple[Array, Array]:
    """(B, 3) F -> F_v (B,) along the vertical (last) axis and |F_h| (B,), the
    size of its horizontal part (the flow-direction component in 2D)."""
    fv = force[:, dim - 1]
    fh = jnp.sqrt(jnp.sum(force[:, : dim - 1] ** 2, axis=1))
    return fv, fh


def update(
    b: Bearings, prm: BearingParams, force: Array, step: Array, dim: int
) -> Bearings:
    """Apply (16) to the loads ``force`` (B, 3) of step ``step`` -> step + 1,
    filtered: a held body whose F_v > F_d (or |F_h| > shear capacity) fails
    now and moves from this step on; the peaks count the loads while held."""
    load = low_pass(b.load, force, prm.alpha)
    fv, fh = vertical_and_horizontal(load, dim)
    breaks = b.held & ((fv > prm.capacity) | (fh > prm.shear_capacity))
    return dataclasses.replace(
        b,
        load=load,
        held=b.held & ~breaks,
        failed_step=jnp.where(breaks, step + 1, b.failed_step),
        peak_uplift=jnp.where(b.held, jnp.maximum(b.peak_uplift, fv), b.peak_uplift),
        peak_horizontal=jnp.where(
            b.held, jnp.maximum(b.peak_horizontal, fh), b.peak_horizontal
        ),
    )


def summary(b: Bearings, prm: BearingParams, dt: float, weight) -> list[str]:
    """One line per body that stands on bearings: peak uplift F_v and peak
    horizontal force while held (also in superstructure weights), and
    whether and when (16) broke the bearings. ``weight``: (B,) M g, N."""
    lines = []
    for k in range(b.held.shape[0]):
        failed = int(b.failed_step[k])
        if not (bool(b.held[k]) or failed >= 0):
            continue  # a free body
        w = float(weight[k])
        up, side = float(b.peak_uplift[k]), float(b.peak_horizontal[k])
        state = (
            f"FAILED at t = {failed * dt:.4g} s (step {failed})"
            if failed >= 0
            else "held to the end"
        )
        lines.append(
            f"body {k}: peak uplift F_v = {up:.4g} N ({up / w:+.3f} W), "
            f"peak horizontal {side:.4g} N ({side / w:.3f} W), "
            f"capacity F_d = {float(prm.capacity[k]):.4g} N: {state}"
        )
    return lines
