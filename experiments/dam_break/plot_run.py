"""Surge front of a saved 2D dam-break run against Martin & Moyce (1952).

    python experiments/dam_break/plot_run.py runs/dam_break_2d/run.h5
Writes front.png beside the run file and prints the RMS error of Z(T).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import tomllib

from emps_jax import analysis, io

DATA = (
    Path(__file__).resolve().parents[2].parent
    / "shared/data/martin_moyce_1952_surge_front.csv"
)


def main(path: str) -> None:
    with io.open_run(path) as f:
        cfg = tomllib.loads(str(f.attrs["config"]))
        a = cfg["scene"]["fluid"][0]["max"][0]
        g = cfg["physics"]["g"]
        l0 = float(f.attrs["l0"])
        tag = f["particles/tag"][:]
        t = f["frames/t"][:]
        z = np.array([analysis.surge_front(x, tag, l0) for x in f["frames/x"]]) / a
    T = t * np.sqrt(2 * g / a)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4), dpi=110)
    if DATA.exists():
        data = analysis.load_csv(DATA)
        rms0, rms, shift = analysis.rms_with_shift(T, z, data["T"], data["Z"], 0.25)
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
