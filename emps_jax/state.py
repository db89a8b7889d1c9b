"""Pytrees that evolve in a simulation: particle tags, error flags, particles, state.

Sizes are static: the particle count N and dimension d never change in a run.
"""

from __future__ import annotations

import dataclasses
import enum

import jax
from jax import Array

from .bearings import Bearings
from .rigid import Bodies


class Tag(enum.IntEnum):
    """What a particle is. Stored as int8 in ``Particles.tag``."""

    FLUID = 0  # moves; number density, pressure, gradient, Laplacian
    WALL = 1  # fixed; gets a pressure and pushes fluid away
    DUMMY = 2  # fixed; counts in number density only (fills r_e behind walls)
    RIGID = 3  # belongs to a rigid body (reserved for the rigid-body module)
    INACTIVE = 4  # padding: takes part in nothing


TAG_NAMES = [t.name.lower() for t in Tag]


class Error(enum.IntFlag):
    """Bit flags raised inside the jitted step and read on the host."""

    NONE = 0
    NAN = 1  # a position, velocity or pressure is not finite
    ESCAPED = 2  # a particle left the simulation domain
    RUNAWAY = 4  # a particle is faster than the runaway speed
    STALE_LIST = 8  # moved > skin/2 with in-step rebuilds off (make_step)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Particles:
    """All particles of a scene.

    x: (N, d) position, m.  v: (N, d) velocity, m/s.
    p: (N,) pressure, Pa (eq. 8).  n: (N,) number density (eq. 9, unitless).
    tag: (N,) int8 ``Tag`` (state, not a constant: a particle may leave the
    run as INACTIVE).
    diffused: (N,) the number density that the stabilised scheme's
    density diffusion has added to each fluid particle since the start, its
    n being (9) + diffused (``fluid.carried_density``); None in the paper
    scheme.
    """

    x: Array
    v: Array
    p: Array
    n: Array
    tag: Array
    diffused: Array | None = None

    def replace(self, **changes) -> Particles:
        return dataclasses.replace(self, **changes)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class State:
    """Everything that changes from step to step (the constants of a run are
    in ``params.Params`` and ``params.Static``).

    step: () int32 number of steps taken since t = 0 (t = step * dt).
    error: () int32 ``Error`` flags, OR-ed over the steps.
    error_step: () int32 first step at which an error was raised (-1: none).
    rebuilds: () int32 neighbour-list rebuilds so far (diagnostic).
    bodies: position, orientation and velocities of the B rigid bodies (B
    may be 0; what they are made of is ``Params.bodies``).
    force, torque: (B, 3) F and N of eqs. (13), (14) in the last step, N, N m.
    bearings: which bodies are still held, and their peak loads (16).
    pressure_force: (B, 3) N, the fluid pressure integrated over each body's
    wetted surface in the last step (``fluid.surface_pressure_force``), a
    second estimate of F beside the momentum exchange of (13).
    dropped: () int32 fluid particles made inactive so far because they
    left the domain (``numerics.on_escape = "drop"``).
    """

    particles: Particles
    step: Array
    error: Array
    error_step: Array
    rebuilds: Array
    bodies: Bodies
    force: Array
    torque: Array
    bearings: Bearings
    pressure_force: Array
    dropped: Array

    def replace(self, **changes) -> State:
        return dataclasses.replace(self, **changes)
