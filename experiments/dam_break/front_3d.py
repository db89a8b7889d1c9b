"""The 3D dam break's surge front, averaged across the channel width, against
the 2D one at the same resolution and precision, and both against Martin &
Moyce (1952).

The 3D case is ``dam_break_3d`` (the Martin & Moyce column across a channel
2a wide, a/l0 = 10); the 2D one is ``dam_break_2d`` at the same l0 and dtype.
The width-averaged 3D front should follow the 2D one, up to the side walls'
drag (the Laplacian sees their zero velocity, with the water's viscosity)
and the few particles across a coarse channel.

    python experiments/dam_break/front_3d.py [--res 10] [--dtype float32]

Writes front_3d.json and front_3d.png beside this script.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from emps_jax import analysis, config, validation
from emps_jax.rollout import Simulation

HERE = Path(__file__).parent
A = validation.MARTIN_MOYCE_A


def front(case: str, a_over_l0: int, dtype: str) -> dict:
    """Z(T) of one run, T = t sqrt(2g/a), Z = width-averaged x_front / a."""
    l0 = A / a_over_l0
    cfg = config.load(
        case,
        [
            f"numerics.l0={l0}",
            f"numerics.dtype='{dtype}'",
            "time.t_end=0.2",
            "time.save_dt=0.0025",
            "time.frames_per_chunk=10",
        ],
    )
    sim = Simulation.from_config(cfg)
    t0 = time.perf_counter()
    frames, stats = sim.run_to_arrays()
    wall = time.perf_counter() - t0
    tag = sim.particles.tag
    z = np.array([analysis.surge_front(x, tag, l0) for x in frames["x"]]) / A
    return {
        "case": case,
        "particles": sim.n_particles,
        "steps": stats["steps"],
        "wall_s": round(wall, 1),
        "T": (frames["t"] * np.sqrt(2 * cfg.physics.g / A)).tolist(),
        "Z": z.tolist(),
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--res", type=int, default=10, help="a / l0")
    ap.add_argument("--dtype", default="float32")
    args = ap.parse_args()
    data = analysis.load_dataset(validation.MARTIN_MOYCE_CSV)
    runs = {d: front(f"dam_break_{d}", args.res, args.dtype) for d in ("2d", "3d")}
    for r in runs.values():
        plain, shifted, shift = validation.martin_moyce_errors(r["T"], r["Z"], 0.25)
        r |= {"rms_no_shift": plain, "rms_shifted": shifted, "shift_T": shift}
    z2, z3 = (np.asarray(runs[d]["Z"]) for d in ("2d", "3d"))
    moving = np.asarray(runs["2d"]["T"]) <= data["T"].max()  # the data's range
    diff = z3[moving] - z2[moving]
    out = {
        "a_over_l0": args.res,
        "dtype": args.dtype,
        "rms_3d_minus_2d": float(np.sqrt(np.mean(diff**2))),
        "max_abs_3d_minus_2d": float(np.abs(diff).max()),
        "mean_3d_minus_2d": float(diff.mean()),
        "runs": runs,
    }
    (HERE / "front_3d.json").write_text(json.dumps(out, indent=1))
    for d, r in runs.items():
        print(
            f"{d}: N = {r['particles']:6d}, {r['wall_s']:.0f} s, RMS against the data "
            f"{r['rms_no_shift']:.3f} (no shift), {r['rms_shifted']:.3f} "
            f"(shift {r['shift_T']:.3f})"
        )
    print(
        f"3D - 2D front over T <= {data['T'].max():.2f}: RMS {out['rms_3d_minus_2d']:.3f}, "
        f"max {out['max_abs_3d_minus_2d']:.3f}, mean {out['mean_3d_minus_2d']:+.3f} (in a)"
    )

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4), dpi=110)
    ax.plot(data["T"], data["Z"], "ko", label="Martin & Moyce 1952")
    for d, r in runs.items():
        ax.plot(r["T"], r["Z"], label=f"E-MPS {d.upper()}, a/l0 = {args.res}")
    ax.set_xlim(0, 3.6)
    ax.set_ylim(0.8, 4.6)
    ax.set_xlabel("T = t sqrt(2g/a)")
    ax.set_ylabel("Z = x_front / a (3D: averaged across the width)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(HERE / "front_3d.png")


if __name__ == "__main__":
    main()
