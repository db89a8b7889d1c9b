"""Still water in a tank (hydrostatic_2d): bottom pressure against rho g H and
the largest particle speed, over 2 s of simulated time.

Pressures (8) are averaged over the second half of the run and over the
particles away from the side walls: the bottom fluid row (centres l0/2 above the
floor) against rho g (H - l0/2), the first wall layer (l0/2 below) against
rho g (H + l0/2), and their mean, the pressure at the floor face, against rho g H.
Speeds are the largest fluid particle speed per frame. The particles per
l0^2 in the settled bulk (the lattice it starts from holds 1) say how much
denser than the lattice the water has packed.

    python experiments/hydrostatic/hydrostatic.py [--set numerics.l0=0.0025 ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from emps_jax import analysis, config
from emps_jax.rollout import Simulation
from emps_jax.state import Tag

HERE = Path(__file__).parent


def run(overrides=()):
    """Returns a dict of measured values (SI units)."""
    cfg = config.load("hydrostatic_2d", list(overrides))
    sim = Simulation.from_config(cfg)
    frames, stats = sim.run_to_arrays()
    tag, l0, g, rho0 = (
        sim.particles.tag,
        cfg.numerics.l0,
        cfg.physics.g,
        cfg.physics.rho0,
    )
    height = sim.particles.fluid_height
    t, x, v, p = (frames[k] for k in ("t", "x", "v", "p"))
    fl = tag == Tag.FLUID
    speed = np.sqrt(np.sum(v[:, fl] ** 2, axis=-1)).max(axis=1)
    settled = t >= 0.5 * t[-1]
    width = cfg.scene.tank[0]
    inner = np.abs(sim.particles.x[:, 0] - 0.5 * width) < 0.25 * width
    rows = np.array(
        [analysis.floor_pressure(x[k], tag, p[k], l0, inner) for k in range(len(t))]
    )
    p_row, p_wall, p_bottom = (
        rows[settled, 0].mean(),
        rows[settled, 1].mean(),
        rows[:, 2],
    )
    expected = rho0 * g * height
    # particles per l0^2 in the bulk: the central half of the width, 3 l0 above
    # the floor to 3 l0 under the fill height (the square lattice holds 1)
    lo, hi = 3 * l0, height - 3 * l0
    band = [
        np.sum(
            fl
            & (np.abs(xk[:, 0] - 0.5 * width) < 0.25 * width)
            & (xk[:, 1] > lo)
            & (xk[:, 1] < hi)
        )
        for xk in x[settled]
    ]
    per_l0_area = float(np.mean(band) * l0 * l0 / (0.5 * width * (hi - lo)))
    scale = np.sqrt(g * height)
    return {
        "l0": l0,
        "particles": sim.n_particles,
        "H": height,
        "p_floor": float(p_bottom[settled].mean()),
        "p_floor_expected": expected,
        "p_floor_error": float(p_bottom[settled].mean() / expected - 1),
        "p_bottom_row_error": float(p_row / (rho0 * g * (height - 0.5 * l0)) - 1),
        "p_bottom_row_error_t0": float(
            rows[0, 0] / (rho0 * g * (height - 0.5 * l0)) - 1
        ),
        "p_wall_layer_error": float(p_wall / (rho0 * g * (height + 0.5 * l0)) - 1),
        "bulk_particles_per_l0_area": per_l0_area,
        "max_speed_all": float(speed.max()),
        "max_speed_settled": float(speed[settled].max()),
        "max_speed_over_sqrt_gH": float(speed.max() / scale),
        "max_speed_settled_over_sqrt_gH": float(speed[settled].max() / scale),
        "wall_s": stats["wall_s"],
        "_t": t,
        "_p_bottom": p_bottom,
        "_speed": speed,
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args()
    r = run(args.set)
    public = {k: v for k, v in r.items() if not k.startswith("_")}
    print(json.dumps(public, indent=1))
    (HERE / "results.json").write_text(json.dumps(public, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(5.5, 5), dpi=110, sharex=True)
    a1.plot(r["_t"], r["_p_bottom"], label="at the floor, E-MPS")
    a1.axhline(r["p_floor_expected"], color="k", ls="--", label="rho g H")
    a1.set_ylabel("pressure (Pa)")
    a1.legend()
    a2.semilogy(r["_t"], r["_speed"] / np.sqrt(9.81 * r["H"]))
    a2.axhline(0.02, color="k", ls="--", label="2 % of sqrt(gH)")
    a2.set_ylabel("max speed / sqrt(gH)")
    a2.set_xlabel("t (s)")
    a2.legend()
    fig.tight_layout()
    fig.savefig(HERE / "hydrostatic.png")


if __name__ == "__main__":
    main()
