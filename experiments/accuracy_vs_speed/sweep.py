"""Accuracy against cost: the 2D dam break against Martin & Moyce (surge front)
and Lobovsky et al. (wall pressure, sensor 1), and the 2D floating box
against Archimedes, over resolution, float32 / float64 and the method settings
that matter (r_e, the close-particle guard, Ma, the density dividing grad P).

Each run records its error, its wall time (compilation included: that is what
a user waits for; about 10-20 s of it on 2 cores), the particle-steps per
second (every particle, and the fluid's alone) and the particle counts. Results are appended to ``results.json`` as
they come (a rerun skips the runs already there; ``--fresh`` starts over);
``plot.py`` draws error against wall time with the Pareto front and writes the
tables.

    python experiments/accuracy_vs_speed/sweep.py [--only mm lobovsky box] [--fresh]

Errors:
* ``mm``: RMS of Z = x_front / a over the tabulated T = t sqrt(2g/a), with the
  best time shift <= 0.25 (the gate; issue 2) and without.
* ``lobovsky``: p* = p / (rho g H) at sensor 1 (1.61 m, 3 mm above the bed):
  the mean over fluid and wall particles within 1.5 l0 of it, a 10 ms running
  mean of frames 2 ms apart; RMS against the digitised mean curve over
  tau = t sqrt(g/H) in [3, 6.6] (after the impact, where the load is the
  quasi-static one a designer uses), the impact time (first p* > 0.5) against
  the experiment's 2.43, and the peak against 2.84.
* ``box``: equilibrium draft of the floating box against Archimedes, relative.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from emps_jax import analysis, bridge, config, validation
from emps_jax.rollout import Simulation

HERE = Path(__file__).parent
A = validation.MARTIN_MOYCE_A  # Martin & Moyce column width, m
H = 0.3  # Lobovsky column height, m
SENSOR = (1.61, 0.003)

SETTINGS = {  # label -> overrides, beside the defaults
    "default": [],
    "r_e 3.1": [
        "numerics.re_density=3.1",
        "numerics.re_gradient=3.1",
        "numerics.re_laplacian=3.1",
    ],
    "no guard": ["numerics.collision_distance=0.0"],
    "Ma 0.1": ["physics.mach=0.1"],
    "local rho": ["numerics.pressure_density='local'"],
}


def runs() -> list[dict]:
    """The sweep: resolution x precision at default settings, then each
    setting at one resolution in float64."""

    def run(study, res, dtype="float64", setting="default"):
        return {"study": study, "res": res, "dtype": dtype, "setting": setting}

    out = [run("mm", r, d) for r in (10, 20, 40, 80) for d in ("float64", "float32")]
    out += [run("mm", 20, setting=s) for s in list(SETTINGS)[1:]]
    out += [run("lobovsky", r, d) for r in (20, 40, 80) for d in ("float64", "float32")]
    out += [run("lobovsky", 40, setting=s) for s in list(SETTINGS)[1:]]
    out += [
        run("box", 10, "float64"),
        run("box", 10, "float32"),
        run("box", 20, "float32"),
    ]
    return out


def key(run: dict) -> str:
    return f"{run['study']}|{run['res']}|{run['dtype']}|{run['setting']}"


def timed(sim: Simulation, on_frames=None) -> dict:
    t0 = time.perf_counter()
    stats = sim.run(on_frames=on_frames, progress=False)
    return {
        "wall_s": round(time.perf_counter() - t0, 2),
        "particles": sim.n_particles,
        "fluid": sim.particles.counts["fluid"],
        "steps": stats["steps"],
        "particle_steps_per_s": round(stats["particle_steps_per_s"]),
        "dt": sim.dt,
    }


def case_of(run: dict) -> config.Config:
    """The Config of one run of the sweep."""
    if run["study"] == "mm":
        return config.load(
            "dam_break_2d",
            [
                f"numerics.l0={A / run['res']}",
                f"numerics.dtype='{run['dtype']}'",
                "time.t_end=0.2",
                "time.save_dt=0.0025",
                "time.frames_per_chunk=10",
            ]
            + SETTINGS[run["setting"]],
        )
    if run["study"] == "lobovsky":
        return config.load(
            "lobovsky_2d",
            [f"numerics.l0={H / run['res']}", f"numerics.dtype='{run['dtype']}'"]
            + SETTINGS[run["setting"]],
        )
    return config.load("floating_box_2d", box_overrides(run))


def box_overrides(run: dict) -> list[str]:
    return [f"numerics.l0={0.06 / run['res']}", f"numerics.dtype='{run['dtype']}'"]


def fluid_count(run: dict) -> int:
    """A run's fluid particles, from its scene alone (nothing compiled)."""
    return bridge.scene_of(case_of(run))[1].counts["fluid"]


def martin_moyce(run: dict) -> dict:
    cfg = case_of(run)
    l0 = cfg.numerics.l0
    sim = Simulation.from_config(cfg)
    tag, fronts, times = sim.particles.tag, [], []

    def on_frames(fr):
        for k in range(len(fr.step)):
            fronts.append(analysis.surge_front(fr.x[k], tag, l0) / A)
            times.append(fr.step[k] * sim.dt)

    out = timed(sim, on_frames)
    t_nd = np.asarray(times) * np.sqrt(2 * cfg.physics.g / A)
    plain, shifted, shift = validation.martin_moyce_errors(t_nd, fronts, 0.25)
    return out | {
        "error": shifted,
        "error_name": "RMS Z, shifted",
        "rms_no_shift": plain,
        "shift": shift,
    }


def lobovsky(run: dict) -> dict:
    cfg = case_of(run)
    l0 = cfg.numerics.l0
    sim = Simulation.from_config(cfg)
    tag, probe, times = sim.particles.tag, [], []

    def on_frames(fr):
        for k in range(len(fr.step)):
            probe.append(
                analysis.probe_pressure(fr.x[k], tag, fr.p[k], SENSOR, 1.5 * l0)
            )
            times.append(fr.step[k] * sim.dt)

    out = timed(sim, on_frames)
    g, rho = cfg.physics.g, cfg.physics.rho0
    width = max(1, round(0.010 / cfg.time.save_dt))
    p_star = analysis.running_mean(np.asarray(probe), width) / (rho * g * H)
    tau = np.asarray(times) * np.sqrt(g / H)
    data = analysis.load_dataset("lobovsky_2014_H300_sensor1.csv")
    after = (data["tau"] >= 3.0) & (data["tau"] <= 6.6)
    rms = float(
        np.sqrt(
            np.mean(
                (np.interp(data["tau"][after], tau, p_star) - data["p_star"][after])
                ** 2
            )
        )
    )
    wet = np.nonzero(p_star > 0.5)[0]
    return out | {
        "error": rms,
        "error_name": "RMS p*, tau 3-6.6",
        "impact_tau": float(tau[wet[0]]) if wet.size else float("nan"),
        "impact_tau_exp": 2.43,
        "peak_p_star": float(p_star.max()),
        "peak_p_star_exp": float(data["p_star"].max()),
        "tau": tau.round(4).tolist(),
        "p_star": p_star.round(4).tolist(),
    }


def floating_box(run: dict) -> dict:
    t0 = time.perf_counter()
    res = validation.floating_box(box_overrides(run))
    wall = time.perf_counter() - t0
    return {
        "wall_s": round(wall, 2),
        "particles": res["particles"],
        "fluid": fluid_count(run),
        "error": abs(res["draft_error"]),
        "error_name": "|draft error|",
        "draft_error": res["draft_error"],
        "heave_period": res["heave_period"],
    }


STUDIES = {"mm": martin_moyce, "lobovsky": lobovsky, "box": floating_box}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", nargs="+", choices=list(STUDIES))
    ap.add_argument("--fresh", action="store_true")
    ap.add_argument("--out", default=str(HERE / "results.json"))
    args = ap.parse_args()
    path = Path(args.out)
    done = {} if args.fresh or not path.exists() else json.loads(path.read_text())
    for run in runs():
        if (args.only and run["study"] not in args.only) or key(run) in done:
            continue
        try:
            result = STUDIES[run["study"]](run)
        except Exception as exc:  # an unstable setting is a result too
            result = {"failed": f"{type(exc).__name__}: {exc}"[:400]}
        done[key(run)] = run | result
        path.write_text(json.dumps(done, indent=1))
        shown = {k: v for k, v in result.items() if k not in ("tau", "p_star")}
        print(key(run), json.dumps(shown), flush=True)


if __name__ == "__main__":
    main()
