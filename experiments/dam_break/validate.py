"""Martin & Moyce (1952) surge front in 2D at a/l0 = 20, 40, 80.

Prints, per resolution, the RMS error of Z = x_front / a over the data's
T = t sqrt(2 g / a), with no time shift and with the best shift of at most 0.25
(the experiment's gate takes time to open), and saves Z(T) as a plot
(``emps_jax.validation.front_history`` and ``martin_moyce_errors``).

    python experiments/dam_break/validate.py [--resolutions 20 40 80] [--dtype float64]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from emps_jax import analysis, validation

HERE = Path(__file__).parent


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--resolutions", type=int, nargs="+", default=[20, 40, 80])
    ap.add_argument("--dtype", default="float64")
    ap.add_argument("--out", default=str(HERE))
    args = ap.parse_args()
    data = analysis.load_dataset(validation.MARTIN_MOYCE_CSV)
    results, curves = [], {}
    for res in args.resolutions:
        t0 = time.perf_counter()
        T, Z, stats, sim = validation.front_history(res, args.dtype)
        wall = time.perf_counter() - t0
        rms0, rms_best, shift = validation.martin_moyce_errors(T, Z, 0.25)
        results.append(
            {
                "a_over_l0": res,
                "particles": sim.n_particles,
                "steps": stats["steps"],
                "wall_s": round(wall, 1),
                "rms_no_shift": round(rms0, 4),
                "rms_shifted": round(rms_best, 4),
                "shift_T": shift,
                "dtype": args.dtype,
            }
        )
        curves[res] = (T, Z)
        print(
            f"a/l0 = {res:3d}: N = {sim.n_particles:6d}, RMS |dZ| = {rms0:.3f} (no shift), "
            f"{rms_best:.3f} (shift {shift:.3f} in T), {wall:.0f} s"
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    lines = [
        "| a/l0 | particles | RMS no shift | RMS shifted | shift in T | wall s |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['a_over_l0']} | {r['particles']} | {r['rms_no_shift']:.3f} | {r['rms_shifted']:.3f} | "
        f"{r['shift_T']:.3f} | {r['wall_s']} |"
        for r in results
    ]
    (out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4), dpi=110)
    ax.plot(data["T"], data["Z"], "ko", label="Martin & Moyce 1952")
    for res, (T, Z) in curves.items():
        ax.plot(T, Z, label=f"E-MPS a/l0 = {res}")
    ax.set_xlim(0, 3.6)
    ax.set_ylim(0.8, 4.6)
    ax.set_xlabel("T = t sqrt(2g/a)")
    ax.set_ylabel("Z = x_front / a")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "surge_front.png")
    print(f"wrote {out / 'surge_front.png'}")


if __name__ == "__main__":
    main()
