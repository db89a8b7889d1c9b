"""Benchmark: B wave heights in one vmapped program against B separate runs.

The scene is the small bridge_section_2d variant of ``common.py`` (l0 = 8 mm,
about 2 400 particles per member) from t = 0, with the deck held (bearing
capacity inf). The batch (``emps_jax.batch.WaveBatch``) steps all members
together with ``fluid.make_step(..., update_list=False)`` and a neighbour-list rebuild
for all members when any member needs one (``rebuild="any"``), and also with
a rebuild every ``--every`` steps (``rebuild="every"``); the separate runs are
the ordinary solver (in-step jax-md updates) on each member's own, unpadded
scene, one compilation per member (their particle counts differ). Both sides
start from the same states and are timed back to back on the same machine;
compilation is timed apart. The batch's results are compared with the
separate runs' (positions, peak uplift).

    python experiments/design/wave_batch.py [--steps 1000] [--count 8]

Writes results/wave_batch.json here.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import common
import jax
import numpy as np

from emps_jax import batch, config
from emps_jax.state import Error

HERE = Path(__file__).parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--count", type=int, default=8, help="wave heights B")
    ap.add_argument("--lo", type=float, default=0.12, help="lowest h0, m")
    ap.add_argument("--hi", type=float, default=0.26, help="tallest h0, m")
    ap.add_argument("--chunk", type=int, default=250, help="steps per chunk")
    ap.add_argument("--every", type=int, default=6, help='rebuild="every" period')
    ap.add_argument("--out", default=str(HERE / "results" / "wave_batch.json"))
    args = ap.parse_args()
    cfg = config.load("bridge_section_2d", common.SETS)
    heights = np.linspace(args.lo, args.hi, args.count)
    t0 = time.perf_counter()
    wb = batch.WaveBatch.build(cfg, heights)
    build_s = time.perf_counter() - t0
    start = wb.states
    print(
        f"{args.count} members, N = {wb.n_particles} (own counts "
        f"{[s.n_particles for s in wb.sims]}), padding {wb.n_pad.tolist()} at "
        f"{wb.pad_spacing / cfg.numerics.l0:.2f} l0, list width {wb.nbr.idx.shape[-1]}, "
        f"dt = {wb.dt:.4g} s; build {build_s:.1f} s"
    )
    runs = {}
    for mode in ("any", "every"):
        wb.states = start
        wb.nbr = wb.allocate(start, wb.extra_capacity)
        r = wb.run(
            args.steps,
            args.chunk,
            rebuild=mode,
            rebuild_every=args.every,
            stop_on_error=False,
        )
        runs[mode] = r
        print(
            f"batched, rebuild={mode}: {r.wall_s:.1f} s (compile {r.compile_s:.1f} s, "
            f"run {r.wall_s - r.compile_s:.1f} s), {r.rebuilds} rebuilds, errors {r.error.tolist()}"
        )
        x_batch = {b: wb.positions(b) for b in range(wb.size)}
        r.x = x_batch
    sep = []
    for b, sim in enumerate(wb.sims):
        out = batch.separate_run(sim, args.steps, args.chunk)
        sep.append(out)
        print(
            f"separate h0 = {heights[b]:.3f} m: {out['wall_s']:.1f} s "
            f"(compile {out['compile_s']:.1f} s), peak {out['peak_uplift']:.4g} N"
        )
    sep_wall = sum(o["wall_s"] for o in sep)
    sep_compile = sum(o["compile_s"] for o in sep)
    rows = {}
    for mode, r in runs.items():
        rel_x = [
            float(np.max(np.abs(r.x[b] - o["x"])) / np.max(np.abs(o["x"])))
            for b, o in enumerate(sep)
        ]
        rel_peak = [
            float(abs(r.peak_uplift[b] / o["peak_uplift"] - 1))
            for b, o in enumerate(sep)
        ]
        rows[mode] = {
            "wall_s": r.wall_s,
            "compile_s": r.compile_s,
            "run_s": r.wall_s - r.compile_s,
            "rebuilds": r.rebuilds,
            "errors": [repr(Error(int(e))) for e in r.error],
            "max_rel_position_error": max(rel_x),
            "max_rel_peak_error": max(rel_peak),
            "wall_ratio_to_separate": r.wall_s / sep_wall,
            "run_ratio_to_separate": (r.wall_s - r.compile_s)
            / (sep_wall - sep_compile),
        }
        print(
            f"rebuild={mode}: batched / separate wall {r.wall_s:.1f} / {sep_wall:.1f} s = "
            f"{r.wall_s / sep_wall:.2f} (without compilation "
            f"{rows[mode]['run_ratio_to_separate']:.2f}); max rel. position error "
            f"{max(rel_x):.2e}, peak error {max(rel_peak):.2e}"
        )
    result = {
        "case": common.SETS,
        "heights_m": heights.tolist(),
        "steps": args.steps,
        "dt_s": wb.dt,
        "particles_padded": wb.n_particles,
        "particles_own": [s.n_particles for s in wb.sims],
        "padding": wb.n_pad.tolist(),
        "padding_spacing_l0": wb.pad_spacing / cfg.numerics.l0,
        "list_width": int(wb.nbr.idx.shape[-1]),
        "platform": jax.devices()[0].platform,
        "devices": len(jax.devices()),
        "cpu_cores": os.cpu_count(),
        "separate": {
            "wall_s": sep_wall,
            "compile_s": sep_compile,
            "run_s": sep_wall - sep_compile,
            "per_member_wall_s": [o["wall_s"] for o in sep],
        },
        "batched": rows,
        "every_steps": args.every,
        "peak_uplift_N_per_m": runs["any"].peak_uplift.tolist(),
        "weight_N_per_m": runs["any"].weight.tolist(),
        "note": "timed back to back on a shared machine (other jobs running)",
    }
    Path(args.out).parent.mkdir(exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1))
    print("wrote", args.out)


if __name__ == "__main__":
    main()
