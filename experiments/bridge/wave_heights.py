"""Which bore washes the deck off? bridge_section_2d over reservoir heights h0.

For each h0 the held deck's peak uplift F_v (filtered as in the run) is set
against the capacity F_d, and the failure time recorded. The bore's height
above still water is given from the shallow-water dam break (Stoker) beside
the depth measured 0.1 m upstream of the deck.

    python experiments/bridge/wave_heights.py [--heights 0.14 0.18 ...] [--set KEY=VALUE ...]

Writes results/wave_heights.json and wave_heights.png here.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from emps_jax import analysis, config  # noqa: E402
from emps_jax.rollout import Simulation  # noqa: E402

HERE = Path(__file__).parent
DEFAULT = ["numerics.l0=0.006", "time.t_end=1.0", "time.save_dt=0.02"]


def one(h0: float, overrides) -> dict:
    cfg = config.load(
        "bridge_section_2d", [*DEFAULT, *overrides, f"bridge.reservoir_height={h0}"]
    )
    sim = Simulation.from_config(cfg)
    t0 = time.perf_counter()
    frames, stats = sim.run_to_arrays()
    wall = time.perf_counter() - t0
    br = sim.state.bearings
    b, g = cfg.bridge, cfg.physics.g
    weight = float(sim.params.bodies.mass[-1]) * g
    x_gauge = b.x - 0.1
    depth = max(
        analysis.gauge(x, v, sim.particles.tag, x_gauge, cfg.numerics.l0)[0]
        for x, v in zip(frames["x"], frames["v"], strict=True)
    )
    bore = analysis.dam_break_bore(h0, b.still_water, g)
    failed = int(br.failed_step[-1])
    return {
        "h0": h0,
        "bore_height_stoker_m": bore["h_m"] - b.still_water,
        "max_depth_at_gauge_m": depth,
        "soffit_m": b.still_water + b.clearance,
        "weight_N_per_m": weight,
        "capacity_N_per_m": float(sim.params.bearings.capacity[-1]),
        "peak_uplift_N_per_m": float(br.peak_uplift[-1]),
        "peak_horizontal_N_per_m": float(br.peak_horizontal[-1]),
        "failed": failed >= 0,
        "failed_time_s": failed * sim.dt if failed >= 0 else None,
        "particles": sim.n_particles,
        "wall_s": wall,
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--heights", type=float, nargs="+", default=[0.14, 0.17, 0.20, 0.23, 0.26, 0.3]
    )
    parser.add_argument("--set", action="append", default=[])
    parser.add_argument(
        "--plot-only", action="store_true", help="redraw from results/wave_heights.json"
    )
    args = parser.parse_args(argv)
    out = HERE / "results"
    if args.plot_only:
        plot(json.loads((out / "wave_heights.json").read_text())["runs"], out)
        return
    rows = []
    for h0 in args.heights:
        r = one(h0, args.set)
        rows.append(r)
        when = f"fails at {r['failed_time_s']:.3f} s" if r["failed"] else "held"
        print(
            f"h0 = {h0:.3f} m  bore {r['bore_height_stoker_m']:.3f} m  gauge depth "
            f"{r['max_depth_at_gauge_m']:.3f} m  peak F_v {r['peak_uplift_N_per_m']:8.2f} N/m "
            f"(F_d {r['capacity_N_per_m']:.2f})  peak F_h {r['peak_horizontal_N_per_m']:7.2f} N/m  "
            f"{when}  [{r['wall_s']:.0f} s]",
            flush=True,
        )
    out.mkdir(exist_ok=True)
    (out / "wave_heights.json").write_text(
        json.dumps({"settings": DEFAULT + args.set, "runs": rows}, indent=2)
    )
    plot(rows, out)


def plot(rows, out):
    h = np.array([r["bore_height_stoker_m"] for r in rows])
    up = np.array([r["peak_uplift_N_per_m"] for r in rows])
    fail = np.array([r["failed"] for r in rows])
    fig, (ax, ax2) = plt.subplots(
        2, 1, figsize=(6, 5), dpi=110, sharex=True, height_ratios=[2, 1]
    )
    ax.plot(h, up, "k-", lw=0.8)
    ax.scatter(h[fail], up[fail], c="tab:red", label="washed off", zorder=3)
    ax.scatter(h[~fail], up[~fail], c="tab:green", label="held", zorder=3)
    ax.axhline(rows[0]["capacity_N_per_m"], color="tab:red", ls="--", lw=1, label="F_d")
    ax.axhline(-rows[0]["weight_N_per_m"], color="0.5", ls=":", lw=1, label="-W")
    ax.set_ylabel("peak net uplift F_v while held, N/m")
    still = config.load("bridge_section_2d").bridge.still_water
    for a in (ax, ax2):
        a.axvline(rows[0]["soffit_m"] - still, color="0.3", lw=0.8, ls="-.")
    t_fail = [r["failed_time_s"] for r in rows]
    ax2.plot(h[fail], [t for t in t_fail if t is not None], "o-", color="tab:red")
    ax2.set_ylabel("failure time, s")
    ax2.set_xlabel(
        "bore height above still water (Stoker), m  (dash-dot: girder soffit)"
    )
    ax2.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title(
        "bridge_section_2d: peak uplift against bore height\n"
        "(a washed-off deck's peak is its filtered load at the failing step)",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(out / "wave_heights.png")
    print(f"wrote {out / 'wave_heights.png'}")


if __name__ == "__main__":
    main()
