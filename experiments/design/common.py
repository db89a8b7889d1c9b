"""The small bridge_section_2d variant that the design experiments share.

A 0.8 m channel with the 1:50 I-girder section at x = 0.45 m, 0.15 m
downstream of a 0.3 m reservoir (h0 = 0.22 m over h1 = 0.08 m), at
l0 = 8 mm (about 2400 particles, dt = 0.109 ms), with the collision guard off
(its velocity jump makes the loads discontinuous in the geometry). The
pre-run (deck held at the lattice design) stops just before the bore reaches
the deck; the design rollouts start there.
"""

from __future__ import annotations

import jax

jax.config.update("jax_enable_x64", True)

from emps_jax import bridge, config, design  # noqa: E402

SETS = [
    *bridge.DESIGN_VARIANT,
    "numerics.collision_distance=0",
    "time.save_dt=0.005",
    "output.plot=false",
]
T_START = 0.145  # s: the bore is about 2 l0 from the deck


def case(t_start: float = T_START, extra=()) -> design.Case:
    """The pre-run variant (see the module docstring)."""
    return design.prepare(config.load("bridge_section_2d", [*SETS, *extra]), t_start)
