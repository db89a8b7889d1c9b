"""Lobovsky et al. (2014) sensor 1 with the paper's E-MPS and the stabilised
scheme side by side, the pressure recorded at every step by a probe.

The 2D dam break of ``lobovsky_2d`` (H = 0.3 m) at H/l0 = 20, 40, 80 (and
160 with ``--res 160``), float64. Sensor 1 is a probe (``[[output.probes]]``)
at (1.61, 0.003) m of radius 1.5 l0: the mean pressure of the fluid and wall
particles in reach, at every step; beside it a fluid-only probe at the same
point (kind "shepard", radius 2 l0: the fluid particles' pressure weighted
and normalised, as SPH codes sample a wall), scored the same way under
"fluid_probe", and a wall probe (kind "wall": the wall particles' pressure
within 2 l0, weighted the same way: what a flush transducer reads) under
"wall_probe". Against the experiment's mean curve
(``data/lobovsky_2014_H300_sensor1.csv``), over tau = t sqrt(g/H) in
[3, 6.6] (after the impact, the quasi-static load a designer uses):

* rms, bias: RMS and mean of p*_sim - p*_exp after a 5 ms running mean;
* noise: standard deviation of the 5 ms running mean around its own 50 ms
  running mean (noise_raw: of the per-step signal);
* peak of the 5 ms, 1 ms and 0.5 ms running means, each against the
  experiment's curve under the same mean (``experiment_peak``: 2.46, 2.68,
  2.76; 2.84 unfiltered), and the impact time, the first tau with p* > 0.5
  (of the 5 ms mean), against 2.43.

    python experiments/loads/lobovsky.py [--res 20 40 80] [--schemes paper stabilised]
        [--set KEY=VALUE ... --tag NAME]   # a variant, e.g. physics.mach=0.1
    python experiments/loads/lobovsky.py --res 40 --schemes paper --members 8 \
        --jitter 1e-6                      # an ensemble: seeds 1..8

An ensemble's members start from the same scene with every fluid
particle moved by up to ``--jitter`` l0 (``scene.jitter``); each keeps its
probes' histories as 0.5 ms block means in results/lobovsky_members.json,
and ``plot.py`` scores the mean of the members' histories: the simulated
counterpart of the experiment's curve, itself a mean over repeats.

Appends to results/lobovsky.json, variants to lobovsky_variants.json (a
rerun skips what is there; --fresh starts over); ``plot.py`` draws the
charts and the table.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import store

from emps_jax import analysis, scene

HERE = Path(__file__).parent
OUT = HERE / "results"
H = 0.3  # m, column height
G = 9.81  # m/s^2, as lobovsky_2d's physics.g (the experiment's tau)
SENSOR = (1.61, 0.003)  # m, on the downstream wall, 3 mm above the bed
TANK = 1.61  # m, the tank's length (lobovsky_2d's scene.tank[0])


def on_the_face(l0: float) -> tuple[float, float]:
    """Sensor 1 on the wall as built: ``scene.build`` makes the tank a whole
    number of l0 long (1.61 m becomes 1.6125 m at H/l0 = 40 and 1.60875 m
    at 80), so the experiment's x = 1.61 m would sit 0.33 l0 in front of
    the face at H/l0 = 40 and 0.33 l0 behind it, inside the wall, at 80,
    and a reach in l0 would take in different particles at each
    resolution. The sensor goes on the face instead."""
    return (scene.built_length(TANK, l0, "scene.tank[0]"), SENSOR[1])


PROBE_NAMES = ("sensor1", "fluid", "wall")  # in the order probes_at declares them
BLOCK = 5e-4  # s, an ensemble member's probe samples (block means)
TAU_IMPACT, PEAK = 2.43, 2.84  # the experiment's (data file)


def running(y, t, window):
    """Centred running mean of y over ``window`` s of the uniform times t."""
    width = max(1, round(window / (t[1] - t[0])))
    return analysis.running_mean(y, width)


def experiment_mean(window: float) -> tuple[np.ndarray, np.ndarray]:
    """The experiment's mean curve after a centred running mean over
    ``window`` s: tau (T,) and p* (T,), like for like with a simulated
    history read after the same mean. The digitised curve is taken as
    piecewise linear in time (where two points share a tau, a vertical
    step), sampled at window / 100 for the mean."""
    data = analysis.load_dataset("lobovsky_2014_H300_sensor1.csv")
    t = data["tau"] / np.sqrt(G / H)
    fine = np.arange(t[0], t[-1], window / 100)
    mean = running(np.interp(fine, t, data["p_star"]), fine, window)
    return fine * np.sqrt(G / H), mean


def experiment_peak(window: float) -> float:
    """The peak p* of the experiment's mean curve after a ``window`` s
    running mean (``experiment_mean``; 0: its largest point, 2.84)."""
    if window <= 0:
        return float(
            analysis.load_dataset("lobovsky_2014_H300_sensor1.csv")["p_star"].max()
        )
    return float(experiment_mean(window)[1].max())


def measure(t, p, cfg) -> dict:
    """The scores of a sensor history p (T,) Pa at times t (T,) s."""
    g, rho = cfg.physics.g, cfg.physics.rho0
    tau = t * np.sqrt(g / H)
    star = p / (rho * g * H)
    mean5, mean1 = running(star, t, 0.005), running(star, t, 0.001)
    mean05 = running(star, t, 0.0005)  # the samples, for 0.5 ms block means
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
        "peak_05ms": float(mean05.max()),
        "impact_tau": float(tau[wet[0]]) if wet.size else float("nan"),
    }


def probes_at(point) -> str:
    """The override declaring the three readings at ``point`` (x, y) m, in
    the order of ``PROBE_NAMES``: sensor 1 (the mean of fluid and wall
    particles within 1.5 l0), the fluid's and the wall's Shepard sums."""
    at = f"point = [{point[0]!r}, {point[1]!r}]"
    return (
        f"output.probes=[{{{at}, name = 'sensor1'}}, "
        f"{{{at}, name = 'sensor1_fluid', kind = 'shepard'}}, "
        f"{{{at}, name = 'sensor1_wall', kind = 'wall'}}]"
    )


def one(res: int, scheme: str, dtype: str, sets: tuple = (), tag: str = "") -> dict:
    probe = probes_at(SENSOR)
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
        "wall_probe": measure(t, rec["pressure"][:, 2], cfg),
        "tau": (t[::keep] * np.sqrt(cfg.physics.g / H)).round(5).tolist(),
        "p_star": star[::keep].round(4).tolist(),
        "p_star_5ms": running(star, t, 0.005)[::keep].round(4).tolist(),
    }


def member_sets(res: int, seed: int, jitter: float, sensor_x=None):
    """A member's overrides of ``lobovsky_2d``, and where its sensors sit:
    (sensor point, overrides). The sensors on the wall's face as built
    (``on_the_face``), or at x = ``sensor_x`` m."""
    face = on_the_face(H / res) if sensor_x is None else (sensor_x, SENSOR[1])
    return face, [
        f"numerics.l0={H / res}",
        probes_at(face),
        f"scene.jitter={jitter}",
        f"scene.seed={seed}",
        f"output.probe_dt={BLOCK}",
    ]


def member(
    res: int, scheme: str, dtype: str, seed: int, jitter: float, sensor_x=None
) -> dict:
    """One member of an ensemble of the same dam break: the fluid's start
    moved by up to ``jitter`` l0 (``scene.jitter``, seed ``seed``). Keeps each
    probe's history as 0.5 ms block means (``output.probe_dt``), p* (T,),
    with the sensors where ``member_sets`` puts them."""
    face, sets = member_sets(res, seed, jitter, sensor_x)
    cfg, sim, stats, wall, rec = store.probed_run("lobovsky_2d", scheme, dtype, sets)
    every = max(1, round(BLOCK / sim.dt))
    t = (rec["step"] - (every - 1) / 2) * sim.dt  # the blocks' centres
    star = rec["pressure"] / (cfg.physics.rho0 * cfg.physics.g * H)
    return {
        "res": res,
        "scheme": scheme,
        "dtype": dtype,
        "seed": seed,
        "jitter": jitter,
        "sensor": list(face),
        "wall_s": round(wall, 1),
        # the samples' times are t0 + k dt (kept as two numbers, not a list)
        "t0": float(t[0]),
        "dt": float(t[1] - t[0]),
        **{name: star[:, k].round(4).tolist() for k, name in enumerate(PROBE_NAMES)},
        "scores": {
            name: measure(t, rec["pressure"][:, k], cfg)
            for k, name in enumerate(PROBE_NAMES)
        },
    }


def member_times(m: dict, n: int) -> np.ndarray:
    """The first n sample times of a member, s."""
    return m["t0"] + m["dt"] * np.arange(n)


def ensemble_scores(members: list[dict], cfg) -> dict:
    """The scores of the members' mean history, per probe: the simulated
    counterpart of the experiment's curve, itself a mean over repeats."""
    n = min(len(m[PROBE_NAMES[0]]) for m in members)
    t = member_times(members[0], n)
    scale = cfg.physics.rho0 * cfg.physics.g * H
    return {
        name: measure(t, np.mean([m[name][:n] for m in members], axis=0) * scale, cfg)
        for name in PROBE_NAMES
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--res", type=int, nargs="+", default=[20, 40, 80])
    ap.add_argument("--schemes", nargs="+", default=["paper", "stabilised"])
    ap.add_argument("--dtype", default="float64")
    ap.add_argument("--set", dest="sets", nargs="*", default=[], metavar="KEY=VALUE")
    ap.add_argument("--tag", default="", help="the variant's name (with --set)")
    ap.add_argument("--fresh", action="store_true")
    ap.add_argument(
        "--members",
        type=int,
        default=0,
        help="an ensemble of jittered runs (seeds 1..M)",
    )
    ap.add_argument("--jitter", type=float, default=0.01, help="in l0, with --members")
    ap.add_argument(
        "--sensor-x",
        type=float,
        default=None,
        help="m, with --members: the sensors there instead of on the face as built "
        "(results/lobovsky_members_at_X.json)",
    )
    args = ap.parse_args()
    if args.members:
        jobs = {
            f"{res}|{scheme}|{args.dtype}|j{args.jitter:g}|s{seed}": {
                "res": res,
                "scheme": scheme,
                "dtype": args.dtype,
                "seed": seed,
                "jitter": args.jitter,
                "sensor_x": args.sensor_x,
            }
            for res in args.res
            for scheme in args.schemes
            for seed in range(1, args.members + 1)
        }
        at = "" if args.sensor_x is None else f"_at_{args.sensor_x:g}"
        path = OUT / f"lobovsky_members{at}.json"
        # one line: the histories would take a line a number
        store.run_all(path, jobs, member, args.fresh, indent=None)
        return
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
