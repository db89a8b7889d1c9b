"""Why the 3D floating box floats high: the still-water level seen two ways.

Runs ``floating_box_3d`` (2 s by default) and, over the last quarter, away
from the box and 3 l0 from the walls, compares (a) the level of the highest
fluid particle of each l0 column plus l0/2 (what ``floating_box.py`` calls
the surface) with (b) the level where a straight-line fit of the pressure of
the fluid below it (more than 4 l0 under (a)) extrapolates to zero, and the
fit's slope with rho0 g. The box's bottom face gives a draft from each level.

    python experiments/floating_box/diagnose_3d.py [--set numerics.l0=0.0075 ...]

Writes results_diagnose_3d.json here.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from floating_box import surface_level, zero_pressure_level  # this folder's

from emps_jax import config
from emps_jax.rollout import Simulation
from emps_jax.state import Tag

HERE = Path(__file__).parent


def levels(x, p, fluid, centre, clear, l0, tank):
    """(top-particle level, zero-pressure level, slope) of one frame."""
    far = (
        fluid
        & (np.hypot(x[:, 0] - centre[0], x[:, 1] - centre[1]) > clear)
        & np.all((x[:, :2] > 3 * l0) & (x[:, :2] < np.asarray(tank[:2]) - 3 * l0), 1)
    )
    top = surface_level(x[far], l0)
    deep = far & (x[:, 2] < top - 4 * l0) & (x[:, 2] > 3 * l0)
    zero, slope = zero_pressure_level(x[deep, 2], p[deep])
    return top, zero, slope


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", action="append", default=["time.t_end=2.0"])
    args = ap.parse_args()
    cfg = config.load("floating_box_3d", args.set)
    sim = Simulation.from_config(cfg)
    frames, _ = sim.run_to_arrays()
    blk, l0 = cfg.scene.bodies[0], cfg.numerics.l0
    height = blk.max[2] - blk.min[2]
    centre = [0.5 * (blk.min[a] + blk.max[a]) for a in (0, 1)]
    fluid = sim.particles.tag == Tag.FLUID
    t = frames["t"]
    rows = []
    for k in np.nonzero(t >= 0.75 * t[-1])[0]:
        top, zero, slope = levels(
            frames["x"][k],
            frames["p"][k],
            fluid,
            centre,
            blk.max[0] - blk.min[0],
            l0,
            cfg.scene.tank,
        )
        rows.append((top, zero, slope, frames["body_x"][k, 0, 2] - 0.5 * height))
    top, zero, slope, bottom = np.mean(rows, axis=0)
    out = {
        "settings": args.set,
        "l0": l0,
        "box_over_l0": round(height / l0),
        "level_top_particle_m": top,
        "level_zero_pressure_m": zero,
        "pressure_slope_over_rho0_g": -slope / (cfg.physics.rho0 * cfg.physics.g),
        "draft_from_top_particle_m": top - bottom,
        "draft_from_zero_pressure_m": zero - bottom,
        "draft_archimedes_m": blk.density / cfg.physics.rho0 * height,
    }
    print(json.dumps(out, indent=1))
    (HERE / "results_diagnose_3d.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
