"""Surge front of a saved 2D dam-break run against Martin & Moyce (1952).

    python experiments/dam_break/plot_run.py runs/dam_break_2d/run.h5
Writes front.png beside the run file and prints the RMS error of Z(T).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from emps_jax import analysis, io, validation


def main(path: str) -> None:
    with io.Run.open(path) as run:
        cfg, l0, tag, t = run.config, run.l0, run.tag, run.times
        a = cfg.scene.fluid[0].max[0]
        z = (
            np.array(
                [
                    analysis.surge_front(run.frame(k).x, tag, l0)
                    for k in range(run.n_frames)
                ]
            )
            / a
        )
    g = cfg.physics.g
    T = t * np.sqrt(2 * g / a)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4), dpi=110)
    data = analysis.load_dataset(validation.MARTIN_MOYCE_CSV)
    rms0, rms, shift = validation.martin_moyce_errors(T, z, 0.25)
    print(
        f"surge front: RMS |Z - Z_exp| = {rms0:.3f} (no shift), {rms:.3f} (shift {shift:.3f} in T)"
    )
    ax.plot(data["T"], data["Z"], "ko", label="Martin & Moyce 1952")
    ax.plot(T, z, label=f"E-MPS, a/l0 = {a / l0:.0f}")
    ax.set_xlabel("T = t sqrt(2g/a)")
    ax.set_ylabel("Z = x_front / a")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    out = Path(path).with_name("front.png")
    fig.savefig(out)
    print(f"plot: {out}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "runs/dam_break_2d/run.h5")
