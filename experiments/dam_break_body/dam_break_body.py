"""Dam break against a rigid box (dam_break_body_2d): snapshots at t = 0 and
t = 1.2 s and the box's trajectory, as in the seed paper's first case.

    python experiments/dam_break_body/dam_break_body.py [--set numerics.l0=...]
Writes snapshots.png, trajectory.png and results.json here (with the case
name appended for another case, e.g. ``--case dam_break_body_3d``, whose
snapshots project the particles on the x-z plane).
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


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--case", default="dam_break_body_2d")
    args = ap.parse_args()
    cfg = config.load(args.case, args.set)
    sim = Simulation.from_config(cfg)
    frames, stats = sim.run_to_arrays()
    t, bx, bq = frames["t"], frames["body_x"][:, 0], frames["body_q"][:, 0]
    if sim.static.dim == 2:
        angle = 2 * np.degrees(np.arctan2(bq[:, 3], bq[:, 0]))  # about z
    else:  # the size of the rotation from the start, about any axis
        angle = analysis.rotation_angle_deg(bq)
    suffix = "" if args.case == "dam_break_body_2d" else f"_{args.case}"
    tag = sim.particles.tag
    results = {
        "case": args.case,
        "particles": sim.n_particles,
        "t_end": float(t[-1]),
        "body_start": bx[0].tolist(),
        "body_end": bx[-1].tolist(),
        "max_rotation_deg": float(np.abs(angle).max()),
        "wall_s": stats["wall_s"],
        "finite": bool(np.isfinite(frames["x"]).all()),
    }
    print(json.dumps(results, indent=1))
    (HERE / f"results{suffix}.json").write_text(json.dumps(results, indent=1))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vert = sim.static.dim - 1
    fig, axes = plt.subplots(2, 1, figsize=(8, 4.5), dpi=110, sharex=True)
    for ax, k in zip(axes, (0, len(t) - 1), strict=True):
        x = frames["x"][k]
        for kind, colour in (
            (Tag.WALL, "0.6"),
            (Tag.FLUID, "tab:blue"),
            (Tag.RIGID, "tab:red"),
        ):
            m = tag == kind
            ax.scatter(x[m, 0], x[m, vert], s=1.5, c=colour, lw=0)
        ax.set_aspect("equal")
        ax.set_title(f"t = {t[k]:.2f} s")
        ax.set_ylabel("z (m)")
    axes[-1].set_xlabel("x (m)")
    fig.tight_layout()
    fig.savefig(HERE / f"snapshots{suffix}.png")
    plt.close(fig)

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(5.5, 4.5), dpi=110, sharex=True)
    a1.plot(t, bx[:, 0], label="x")
    a1.plot(t, bx[:, vert], label="z" if vert == 2 else "y (vertical)")
    a1.set_ylabel("centre of mass (m)")
    a1.legend()
    a2.plot(t, angle)
    a2.set_ylabel("rotation (deg)")
    a2.set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(HERE / f"trajectory{suffix}.png")


if __name__ == "__main__":
    main()
