"""Archimedes in 3D without the free-surface level: two boxes of 0.4 and 0.6
rho0 float side by side in one tank (``pair_3d.toml``). The difference of
their equilibrium bottoms, (rho_B - rho_A) / rho0 h by Archimedes, does not
depend on where the still-water surface is taken to be; each box's draft
does, so it is given from three levels:

* ``top``: the highest fluid particle of each l0 column plus l0/2 (what
  ``floating_box.py`` uses);
* ``zero_pressure``: where a straight-line fit of the fluid pressure under
  the surface (more than 3 l0 below ``top``) reaches zero;
* ``volume``: the fluid's particle volume N l0^3 plus the boxes' submerged
  volume, spread over the tank's floor.

Columns count as far from the boxes when their centre is more than 2 l0 from
either box's footprint and 2 l0 from the walls. The particles per l0^3 in
the far columns' bulk (3 l0 above the floor to 3 l0 under ``top``) are
recorded too (``rho_count_over_rho0``); the settled fluid is layered near
walls and bodies, so this count depends on where its window starts, and it
is not the density the boxes float in (their buoyancy per metre of depth is).
Averages over the last quarter of the run. The bottoms are taken as the
centre of mass minus h/2, which holds while the boxes float upright: their
largest rotation is recorded (``tilt_max_deg``) to show that they do.

    python experiments/floating_box/archimedes_3d.py [--set numerics.l0=0.006 ...]

Writes results_archimedes_3d_<h/l0>l0.json and archimedes_3d_<h/l0>l0.png here.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from emps_jax import analysis, config
from emps_jax.rollout import Simulation
from emps_jax.state import Tag
from emps_jax.validation import far_from, far_levels

HERE = Path(__file__).parent


def frame_levels(x, p, fluid, lo, hi, cfg):
    """Levels (m), pressure slope (/ rho0 g) and rho_count / rho0 of one frame;
    the boxes' footprints are [lo_k, hi_k] (B, 2)."""
    l0, tank, g, rho0 = cfg.numerics.l0, cfg.scene.tank, cfg.physics.g, cfg.physics.rho0
    grid = np.stack(
        np.meshgrid(*[(np.arange(round(t / l0)) + 0.5) * l0 for t in tank[:2]]), -1
    )
    n_columns = int(far_from(grid, lo, hi, tank, 2 * l0).sum())
    top, zero, slope, deep = far_levels(x, p, fluid, lo, hi, tank, l0)
    count = deep.sum() * l0**3 / (n_columns * l0 * l0 * (top - 6 * l0))
    return top, zero, -slope / (rho0 * g), count


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args()
    cfg = config.load(str(HERE / "pair_3d.toml"), args.set)
    sim = Simulation.from_config(cfg)
    frames, stats = sim.run_to_arrays()
    l0, rho0, tank = cfg.numerics.l0, cfg.physics.rho0, cfg.scene.tank
    boxes = cfg.scene.bodies
    fluid = sim.particles.tag == Tag.FLUID
    body = np.asarray(sim.particles.body)
    x0 = np.asarray(sim.particles.x)
    extent = np.array(  # (B, 3) side lengths of each body's particle block
        [np.ptp(x0[body == k], axis=0) + l0 for k in range(len(boxes))]
    )
    heights = extent[:, 2]
    t = frames["t"]
    late = t >= 0.75 * t[-1]
    bottoms = frames["body_x"][:, :, 2] - 0.5 * heights  # (F, B), if upright
    tilt = analysis.rotation_angle_deg(frames["body_q"])  # (F, B): must stay small
    rows = np.array(
        [
            frame_levels(
                frames["x"][k],
                frames["p"][k],
                fluid,
                xy - 0.5 * extent[:, :2],
                xy + 0.5 * extent[:, :2],
                cfg,
            )
            for k, xy in enumerate(frames["body_x"][:, :, :2])
        ]
    )  # (F, 4): top, zero_pressure, slope, count
    bottom = bottoms[late].mean(0)
    top, zero, slope, count = rows[late].mean(0)
    submerged = np.sum(extent[:, 0] * extent[:, 1] * np.clip(top - bottom, 0, heights))
    volume = (fluid.sum() * l0**3 + submerged) / (tank[0] * tank[1])
    ratio = np.array([b.density for b in boxes]) / rho0
    out = {
        "settings": args.set,
        "l0": l0,
        "particles": sim.n_particles,
        "box_over_l0": np.round(extent / l0).astype(int).tolist(),
        "density_over_rho0": ratio.tolist(),
        "bottom_m": bottom.tolist(),
        "bottom_difference_m": float(bottom[0] - bottom[1]),
        "bottom_difference_archimedes_m": float((ratio[1] - ratio[0]) * heights[0]),
        "rho_count_over_rho0": float(count),
        "pressure_slope_over_rho0_g": float(slope),
        "levels_m": {
            "top": float(top),
            "zero_pressure": float(zero),
            "volume": float(volume),
        },
        "draft_archimedes_m": (ratio * heights).tolist(),
        "tilt_max_deg": tilt.max(0).tolist(),
        "wall_s": stats["wall_s"],
    }
    out["bottom_difference_error"] = (
        out["bottom_difference_m"] / out["bottom_difference_archimedes_m"] - 1
    )
    # buoyancy per metre of depth, / rho0 g A, from the two boxes' difference,
    # and the level under which that buoyancy acts
    stiffness = out["bottom_difference_archimedes_m"] / out["bottom_difference_m"]
    out["buoyancy_stiffness_over_rho0_g"] = stiffness
    out["level_of_buoyancy_m"] = float(np.mean(bottom + ratio * heights / stiffness))
    out["draft_error"] = {
        name: (((level - bottom) / (ratio * heights)) - 1).tolist()
        for name, level in out["levels_m"].items()
    }
    print(json.dumps(out, indent=1))
    stem = f"archimedes_3d_{round(heights[0] / l0)}l0"
    (HERE / f"results_{stem}.json").write_text(json.dumps(out, indent=1) + "\n")
    plot(t, rows[:, :2], bottoms, ratio, heights, HERE / f"{stem}.png")


def plot(t, levels, bottoms, ratio, heights, path):
    """Each box's draft against time below the top-particle level (solid) and
    below the zero-pressure level (thin), with Archimedes' value (dashed).
    levels: (F, 2) top and zero-pressure levels; bottoms: (F, B), m."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.5), dpi=110)
    for k, col in enumerate(("C0", "C1")):
        label = f"{ratio[k]:.1f} rho0 box"
        ax.plot(
            t, 1e3 * (levels[:, 0] - bottoms[:, k]), col, label=f"{label}, top level"
        )
        ax.plot(
            t,
            1e3 * (levels[:, 1] - bottoms[:, k]),
            col,
            lw=0.7,
            label=f"{label}, zero-pressure level",
        )
        ax.axhline(1e3 * ratio[k] * heights[k], color=col, ls="--", lw=1)
    ax.set_xlabel("t after release (s)")
    ax.set_ylabel("draft (mm)")
    ax.set_title("dashed: Archimedes, (rho_body / rho0) h", fontsize=8)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)


if __name__ == "__main__":
    main()
