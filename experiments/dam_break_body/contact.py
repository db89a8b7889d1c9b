"""Does wall pressure alone keep a body out of the bed and the walls?

Runs dam_break_body_2d (the bore sweeps the box along the bed into the far
wall) with the collision guard off (numerics.collision_distance = 0: only the
walls' pressure acts) and with the default guard (0.85 l0, restitution 0.2),
and records the smallest distance between a body particle and a wall
particle over all frames, in l0 (1 l0 is the lattice spacing at rest; below
about 0.5 l0 the body is passing into the wall).

    python experiments/dam_break_body/contact.py

Writes contact.json here.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from emps_jax import config
from emps_jax.rollout import Simulation, SimulationError
from emps_jax.state import Tag

HERE = Path(__file__).parent


def closest_approach(overrides) -> dict:
    cfg = config.load("dam_break_body_2d", overrides)
    sim = Simulation.from_config(cfg)
    frames = []
    error = None
    try:
        sim.run(on_frames=frames.append, progress=False)
    except SimulationError as e:
        error = str(e)
    x = np.concatenate([f.x for f in frames])
    t = np.concatenate([f.step for f in frames]) * sim.dt
    tag, l0 = sim.particles.tag, cfg.numerics.l0
    walls = cKDTree(sim.particles.x[tag == Tag.WALL])
    body = tag == Tag.RIGID
    gaps = np.array([walls.query(xk[body])[0].min() / l0 for xk in x])
    k = int(np.argmin(gaps))
    return {
        "overrides": overrides,
        "min_gap_l0": float(gaps[k]),
        "at_t_s": float(t[k]),
        "frames": len(t),
        "error": error,
    }


def main():
    rows = [
        closest_approach(["numerics.collision_distance=0"]),
        closest_approach([]),
    ]
    for r in rows:
        print(
            f"{r['overrides'] or 'default guard'}: closest body-wall distance "
            f"{r['min_gap_l0']:.3f} l0 at t = {r['at_t_s']:.3f} s"
            + (f"; stopped: {r['error']}" if r["error"] else "")
        )
    (HERE / "contact.json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
