"""Bridge section, default bore: do the deck loads converge with l0 and
precision, and does the bearing verdict hang on the low-pass?

``bridge_section_2d`` with the deck held throughout (capacity 1e9 W), its
loads recorded at every step (the run's probe records): the momentum
exchange F of (13) and the fluid pressure integrated over the deck's
surface (``fluid.surface_pressure_force``, minus the weight so that both
are net loads). For l0 = 8, 6, 4, 3 mm, float32 and float64, the paper's
scheme and the stabilised one, and the bearings' low-pass of 0 (raw), 2 and
10 ms applied to the same history: the peak uplift F_v, the peak horizontal
force |F_h| and the failure time of the default bearings (F_d = 0.5 W: the
first time the filtered F_v exceeds it; a held run is the same run as a
failing one until then).

    python experiments/loads/bridge_convergence.py [--l0 8 6 4 3] [--dtypes float64 float32]
        [--schemes paper stabilised] [--fresh]
        [--set KEY=VALUE ... --tag NAME]   # a variant, e.g. numerics.gradient='corrected'

Appends to results/bridge_convergence.json, variants to
bridge_convergence_variants.json; ``plot.py``
writes the table and the chart.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import store

from emps_jax import bearings

HERE = Path(__file__).parent
OUT = HERE / "results"
FILTERS = (0.0, 0.002, 0.010)  # s
CAPACITY = 0.5  # W, the default bearings
T_END = 0.8  # s


def filtered(force, dt, filter_time, start):
    """The bearings' low-pass (``bearings.low_pass``) of a (T, 3) history."""
    alpha = bearings.filter_weight(dt, filter_time)
    out, load = np.empty_like(force), np.asarray(start, float)
    for k, f in enumerate(force):
        load = load + alpha * (f - load)
        out[k] = load
    return out


def longest_run(over: np.ndarray) -> int:
    """The most consecutive True entries of a boolean history."""
    if not over.any():
        return 0
    edges = np.diff(np.concatenate([[0], over.astype(int), [0]]))
    return int(np.max(np.nonzero(edges == -1)[0] - np.nonzero(edges == 1)[0]))


def scores(t, force, weight, dt) -> dict:
    """Peak F_v, peak |F_h| (in W) and the failure time at F_d = 0.5 W for
    each filter of a (T, 3) net-load history; and how much the load
    overshoots F_d: the impulse of F_v - F_d where positive (W ms) and the
    longest time it stays above (ms), the measures a bearing's failure
    under a short overload would hang on."""
    start = np.array([0.0, -weight])
    out = {}
    for ft in FILTERS:
        load = filtered(force, dt, ft, start)
        fv, fh = load[:, 1] / weight, np.abs(load[:, 0]) / weight
        over = np.nonzero(fv > CAPACITY)[0]
        out[f"{ft * 1e3:g}ms"] = {
            "peak_uplift": float(fv.max()),
            "peak_uplift_t": float(t[np.argmax(fv)]),
            "peak_horizontal": float(fh.max()),
            "failed_t": float(t[over[0]]) if over.size else None,
            "impulse_over_W_ms": float(
                np.sum(np.maximum(fv - CAPACITY, 0.0)) * dt * 1e3
            ),
            "longest_over_ms": longest_run(fv > CAPACITY) * dt * 1e3,
        }
    return out


def one(
    l0_mm: float, dtype: str, scheme: str, sets: tuple = (), on_frames=None
) -> dict:
    """The held deck's loads of one run (``sets``: more overrides;
    ``on_frames``: handed each chunk of 10 ms frames)."""
    overrides = [
        f"numerics.l0={l0_mm / 1000}",
        "bridge.bearing_capacity=1e9",
        f"time.t_end={T_END}",
        *sets,
    ]
    cfg, sim, stats, wall, rec = store.probed_run(
        "bridge_section_2d", scheme, dtype, overrides, on_frames
    )
    deck = -1  # the bridge deck is the last body
    force = rec["force"][:, deck, :2]
    weight = float(sim.params.bodies.mass[deck]) * cfg.physics.g
    surface = rec["pressure_force"][:, deck, :2] - np.array([0.0, weight])  # net
    t = rec["step"] * sim.dt
    keep = max(1, round(5e-4 / sim.dt))  # the history in 0.5 ms means, for the charts

    def means(y):
        blocks = len(y) // keep
        return y[: blocks * keep].reshape(blocks, keep).mean(axis=1).round(4).tolist()

    return {
        "l0_mm": l0_mm,
        "dtype": dtype,
        "scheme": scheme,
        "sets": list(sets),
        "particles": sim.n_particles,
        "steps": stats["steps"],
        "dt": sim.dt,
        "wall_s": round(wall, 1),
        "weight": weight,
        "momentum": scores(t, force, weight, sim.dt),
        "surface": scores(t, surface, weight, sim.dt),
        "t": means(t),
        "fv_raw": means(force[:, 1] / weight),
        "fv_surface": means(surface[:, 1] / weight),
        "fh_raw": means(force[:, 0] / weight),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--l0", type=float, nargs="+", default=[8, 6, 4, 3])
    ap.add_argument("--dtypes", nargs="+", default=["float64", "float32"])
    ap.add_argument("--schemes", nargs="+", default=["paper", "stabilised"])
    ap.add_argument("--set", dest="sets", nargs="*", default=[], metavar="KEY=VALUE")
    ap.add_argument("--tag", default="", help="the variant's name (with --set)")
    ap.add_argument("--fresh", action="store_true")
    args = ap.parse_args()
    if args.sets and not args.tag:
        ap.error("--set needs a --tag naming the variant")
    suffix = f"|{args.tag}" if args.tag else ""
    jobs = {
        f"{l0:g}|{dtype}|{scheme}{suffix}": {
            "l0_mm": l0,
            "dtype": dtype,
            "scheme": scheme,
            "sets": tuple(args.sets),
        }
        for l0 in args.l0
        for scheme in args.schemes
        for dtype in args.dtypes
    }
    name = "bridge_convergence_variants.json" if args.tag else "bridge_convergence.json"
    store.run_all(OUT / name, jobs, one, args.fresh)


if __name__ == "__main__":
    main()
