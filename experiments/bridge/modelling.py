"""Model no more than the question needs: what each modelling choice of the
bridge-section scene costs and what it changes in the answer.

The question: does the default bore (h0 = 0.22 m over 0.08 m still water)
lift the deck of ``bridge_section_2d`` off its bearings? Its answer is the
peak net uplift F_v on a held deck (the bearings never fail here, so the
whole bore acts): the deck fails for any capacity F_d below it (16). Each
variant changes one choice against the reference (l0 = 6 mm, float64, the
2 m flume) and records particles, wall time, the peak uplift, the peak
horizontal force and when the peak uplift came.

    python experiments/bridge/modelling.py [--fresh]

Writes results/modelling.json and results/modelling.md (a rerun skips the
variants already there). The 3D row is not rerun here (36 min): it quotes
the committed ``bridge_3d`` run (results/bridge_3d_summary.json), a different
scene (5 spans, piers, l0 = 15 mm, float32) whose bearings failed, so only
its failure time compares.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from emps_jax import config
from emps_jax.rollout import Simulation

HERE = Path(__file__).parent
OUT = HERE / "results"
BASE = [
    "bridge.bearing_capacity=1e9",  # held throughout: the full peak uplift
    "time.t_end=0.8",
    "time.save_dt=0.01",
]
VARIANTS = {  # label -> overrides on top of BASE
    "reference: l0 6 mm, float64, 2 m flume": ["numerics.l0=0.006"],
    "coarser: l0 8 mm": ["numerics.l0=0.008"],
    "finer: l0 4 mm (float32)": ["numerics.l0=0.004", "numerics.dtype='float32'"],
    "float32 (l0 6 mm)": ["numerics.l0=0.006", "numerics.dtype='float32'"],
    "shorter flume: 1.6 m (0.4 m behind the deck)": [
        "numerics.l0=0.006",
        "scene.tank=[1.6, 0.3]",
    ],
    "default bearings (F_d = 0.5 W), l0 6 mm": [
        "numerics.l0=0.006",
        "bridge.bearing_capacity=0.5",
    ],
}


def one(overrides: list[str]) -> dict:
    cfg = config.load("bridge_section_2d", BASE + overrides)
    sim = Simulation.from_config(cfg)
    t0 = time.perf_counter()
    frames, stats = sim.run_to_arrays()
    wall = time.perf_counter() - t0
    br = sim.state.bearings
    load = frames["body_load"][:, -1, :]  # (F, 3) filtered, N/m
    vert = sim.static.dim - 1
    failed = int(br.failed_step[-1])
    return {
        "particles": sim.n_particles,
        "steps": stats["steps"],
        "wall_s": round(wall, 1),
        "particle_steps_per_s": round(stats["particle_steps_per_s"]),
        "weight_N_per_m": float(sim.params.bodies.mass[-1]) * cfg.physics.g,
        "peak_uplift_N_per_m": float(br.peak_uplift[-1]),
        "peak_uplift_time_s": float(frames["t"][int(np.argmax(load[:, vert]))]),
        "peak_horizontal_N_per_m": float(br.peak_horizontal[-1]),
        # the mean F over each 10 ms between frames: a load a designer would
        # take, less sensitive to E-MPS pressure spikes than the 2 ms filter
        "peak_uplift_10ms_N_per_m": float(frames["body_force"][:, -1, vert].max()),
        "failed_time_s": failed * sim.dt if failed >= 0 else None,
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fresh", action="store_true")
    ap.add_argument("--table", action="store_true", help="only redraw the table")
    args = ap.parse_args()
    OUT.mkdir(exist_ok=True)
    path = OUT / "modelling.json"
    done = {} if args.fresh or not path.exists() else json.loads(path.read_text())
    for label, overrides in VARIANTS.items():
        if label in done or args.table:
            continue
        done[label] = {"overrides": overrides} | one(overrides)
        path.write_text(json.dumps(done, indent=1))
        print(label, done[label], flush=True)
    table(done)


def table(done: dict) -> None:
    """Peaks in deck weights W (net uplift is near zero, so relative
    changes would mislead): each variant and its difference from the
    reference, in W; the 10 ms mean only while the deck was held."""
    ref = done[next(iter(VARIANTS))]
    w = ref["weight_N_per_m"]
    lines = [
        f"W = {w:.2f} N/m (deck weight); F_d of the default bearings = 0.5 W",
        "",
        "| scene | particles | wall s | peak F_v, 2 ms filter, W | vs ref. "
        "| peak F_v, 10 ms mean, W | vs ref. | peak F_h, W | vs ref. | failed at s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]

    def cell(r, k):
        return r[k] / w, (r[k] - ref[k]) / w

    for label, r in done.items():
        up, dup = cell(r, "peak_uplift_N_per_m")
        fh, dfh = cell(r, "peak_horizontal_N_per_m")
        held = r["failed_time_s"] is None
        mean = (
            "{:.2f} | {:+.2f}".format(*cell(r, "peak_uplift_10ms_N_per_m"))
            if held
            else "- (moved) | -"
        )
        fail = "held" if held else f"{r['failed_time_s']:.3f}"
        lines.append(
            f"| {label} | {r['particles']} | {r['wall_s']:.0f} | {up:.2f} | {dup:+.2f} "
            f"| {mean} | {fh:.2f} | {dfh:+.2f} | {fail} |"
        )
    three = json.loads((OUT / "bridge_3d_summary.json").read_text())
    w3 = three["weight_N"]
    lines.append(
        f"| 3D, 5 spans with piers (committed `bridge_3d` run, l0 15 mm, float32, "
        f"F_d = 0.5 W) | {three['particles']} | ≈ 2160 (shared cores) | "
        f"{three['peak_uplift_N'] / w3:.2f} (capped by failure) | - | - | - "
        f"| {three['peak_horizontal_N'] / w3:.2f} | - | {three['failed_time_s']:.3f} |"
    )
    (OUT / "modelling.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
