"""Lobovsky et al. (2014) sensor 1 with the paper's E-MPS and the stabilised
scheme side by side, the pressure recorded at every step by a probe.

The 2D dam break of ``lobovsky_2d`` (H = 0.3 m) at H/l0 = 20, 40, 80 (and
160 with ``--res 160``), float64. Sensor 1 is a probe (``[[output.probes]]``)
at (1.61, 0.003) m of radius 1.5 l0: the mean pressure of the fluid and wall
particles in reach, at every step; beside it a fluid-only probe at the same
point (kind "shepard", radius 2 l0: the fluid particles' pressure weighted
and normalised, as SPH codes sample a wall), scored the same way under
"fluid_probe". Against the experiment's mean curve
(``data/lobovsky_2014_H300_sensor1.csv``), over tau = t sqrt(g/H) in
[3, 6.6] (after the impact, the quasi-static load a designer uses):

* rms, bias: RMS and mean of p*_sim - p*_exp after a 5 ms running mean;
* noise: standard deviation of the 5 ms running mean around its own 50 ms
  running mean (noise_raw: of the per-step signal);
* peak (of the 5 ms mean, and of the 1 ms mean) against 2.84, and the
  impact time, the first tau with p* > 0.5, against 2.43.

    python experiments/loads/lobovsky.py [--res 20 40 80] [--schemes paper stabilised]
        [--set KEY=VALUE ... --tag NAME]   # a variant, e.g. physics.mach=0.1

Appends to results/lobovsky.json, variants to lobovsky_variants.json (a
rerun skips what is there; --fresh starts over); ``plot.py`` draws the
charts and the table.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import store

from emps_jax import analysis

HERE = Path(__file__).parent
OUT = HERE / "results"
H = 0.3  # m, column height
SENSOR = (1.61, 0.003)
TAU_IMPACT, PEAK = 2.43, 2.84  # the experiment's (data file)


def running(y, t, window):
    """Centred running mean of y over ``window`` s of the uniform times t."""
    width = max(1, round(window / (t[1] - t[0])))
    return analysis.running_mean(y, width)


def measure(t, p, cfg) -> dict:
    """The scores of a sensor history p (T,) Pa at times t (T,) s."""
    g, rho = cfg.physics.g, cfg.physics.rho0
    tau = t * np.sqrt(g / H)
    star = p / (rho * g * H)
    mean5, mean1 = running(star, t, 0.005), running(star, t, 0.001)
    slow = running(mean5, t, 0.050)
    data = analysis.load_dataset("lobovsky_2014_H300_sensor1.csv")
    after = (data["tau"] >= 3.0) & (data["tau"] <= 6.6)
    diff = np.interp(data["tau"][after], tau, mean5) - data["p_star"][after]
    window = (tau >= 3.0) & (tau <= 6.6)
    wet = np.nonzero(mean5 > 0.5)[0]
    return {
        "rms": float(np.sqrt(np.mean(diff**2))),
        "bias": float(np.mean(diff)),
        "noise": float(np.std((mean5 - slow)[window])),
        "noise_raw": float(np.std((star - slow)[window])),
        "peak": float(mean5.max()),
        "peak_1ms": float(mean1.max()),
        "impact_tau": float(tau[wet[0]]) if wet.size else float("nan"),
    }


def one(res: int, scheme: str, dtype: str, sets: tuple = (), tag: str = "") -> dict:
    point = f"point = [{SENSOR[0]}, {SENSOR[1]}]"
    probe = (
        f"output.probes=[{{{point}, name = 'sensor1'}}, "
        f"{{{point}, name = 'sensor1_fluid', kind = 'shepard'}}]"
    )
    cfg, sim, stats, wall, rec = store.probed_run(
        "lobovsky_2d", scheme, dtype, [f"numerics.l0={H / res}", probe, *sets]
    )
    p = rec["pressure"][:, 0]
    t = rec["step"] * sim.dt
    # the history at 0.5 ms for the charts (the scores use every step)
    keep = max(1, round(5e-4 / sim.dt))
    star = p / (cfg.physics.rho0 * cfg.physics.g * H)
    return {
        "res": res,
        "scheme": scheme,
        "dtype": dtype,
        "variant": tag,
        "sets": list(sets),
        "particles": sim.n_particles,
        "steps": stats["steps"],
        "wall_s": round(wall, 1),
        "particle_steps_per_s": round(stats["particle_steps_per_s"]),
        **measure(t, p, cfg),
        "fluid_probe": measure(t, rec["pressure"][:, 1], cfg),
        "tau": (t[::keep] * np.sqrt(cfg.physics.g / H)).round(5).tolist(),
        "p_star": star[::keep].round(4).tolist(),
        "p_star_5ms": running(star, t, 0.005)[::keep].round(4).tolist(),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--res", type=int, nargs="+", default=[20, 40, 80])
    ap.add_argument("--schemes", nargs="+", default=["paper", "stabilised"])
    ap.add_argument("--dtype", default="float64")
    ap.add_argument("--set", dest="sets", nargs="*", default=[], metavar="KEY=VALUE")
    ap.add_argument("--tag", default="", help="the variant's name (with --set)")
    ap.add_argument("--fresh", action="store_true")
    args = ap.parse_args()
    if args.sets and not args.tag:
        ap.error("--set needs a --tag naming the variant")
    suffix = f"|{args.tag}" if args.tag else ""
    jobs = {
        f"{res}|{scheme}|{args.dtype}{suffix}": {
            "res": res,
            "scheme": scheme,
            "dtype": args.dtype,
            "sets": tuple(args.sets),
            "tag": args.tag,
        }
        for res in args.res
        for scheme in args.schemes
    }
    # variants in a file of their own (a run of the defaults may be writing its)
    name = "lobovsky_variants.json" if args.tag else "lobovsky.json"
    store.run_all(OUT / name, jobs, one, args.fresh)


if __name__ == "__main__":
    main()
