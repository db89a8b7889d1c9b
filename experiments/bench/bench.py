"""Throughput of the E-MPS step in a real dam-break run, neighbour rebuilds
included: particle-steps per second and peak memory.

Each case runs in its own process (so that peak RSS is its own): the dam break
from rest, frames every 50 steps (the list is rebuilt at every frame, and
whenever a particle moved more than skin/2). The first chunk (compilation) is
timed apart; the rate is over the chunks after it. Particle-steps count every
particle in the step (fluid, wall and dummy), as the peers' figures do.

    python experiments/bench/bench.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).parent
A = 0.05715
CASES = [  # name, case, a/l0, steps timed
    ("2d_24k", "dam_break_2d", 100, 600),
    ("2d_90k", "dam_break_2d", 200, 400),
    ("3d_100k", "dam_break_3d", 23, 100),
]


def one(case: str, a_over_l0: int, steps: int, dtype: str) -> dict:
    import jax

    from emps_jax import config
    from emps_jax.rollout import Simulation

    l0 = A / a_over_l0
    tank = "[0.4, 0.1715]" if case == "dam_break_2d" else "[0.2286, 0.05715, 0.1715]"
    block = (
        ""
        if case == "dam_break_2d"
        else "scene.fluid=[{min=[0,0,0],max=[0.05715,0.05715,0.1143]}]"
    )
    overrides = [
        f"numerics.l0={l0}",
        f"numerics.dtype={dtype}",
        f"scene.tank={tank}",
        "time.frames_per_chunk=2",
        "time.t_end=1.0",
    ] + ([block] if block else [])
    cfg = config.load(case, overrides)
    probe = Simulation.from_config(cfg)
    save_dt = 50 * probe.params.dt
    cfg = config.load(case, overrides + [f"time.save_dt={save_dt}"])
    sim = Simulation.from_config(cfg)
    per_chunk = 2 * sim.save_every
    sim.n_frames = 2  # warm-up chunk: compile and the first 100 steps
    t0 = time.perf_counter()
    sim.run(progress=False)
    compile_s = time.perf_counter() - t0
    r0 = int(sim.state.rebuilds)
    sim.n_frames = 2 + 2 * max(1, steps // per_chunk)
    stats = sim.run(progress=False)
    return {
        "case": case,
        "dim": sim.params.dim,
        "dtype": dtype,
        "a_over_l0": a_over_l0,
        "particles": sim.n_particles,
        "fluid": sim.particles.counts["fluid"],
        "steps": stats["steps"],
        "wall_s": round(stats["wall_s"], 2),
        "first_chunk_s": round(compile_s, 1),
        "particle_steps_per_s": round(stats["particle_steps_per_s"]),
        "ms_per_step": round(1e3 * stats["wall_s"] / stats["steps"], 2),
        "rebuilds": int(sim.state.rebuilds) - r0,
        "neighbour_capacity": stats["neighbour_capacity"],
        "peak_rss_mib": round(
            resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        ),
        "backend": jax.default_backend(),
        "device": str(jax.devices()[0]),
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="2D 24k float32 only")
    ap.add_argument("--one", nargs=4, metavar=("CASE", "A_OVER_L0", "STEPS", "DTYPE"))
    ap.add_argument("--out", default=str(HERE / "results.json"))
    args = ap.parse_args()
    if args.one:
        c, res, steps, dtype = args.one
        print(json.dumps(one(c, int(res), int(steps), dtype)))
        return
    rows = []
    cases = CASES[:1] if args.quick else CASES
    for name, case, res, steps in cases:
        for dtype in ("float32",) if args.quick else ("float32", "float64"):
            out = subprocess.run(
                [sys.executable, __file__, "--one", case, str(res), str(steps), dtype],
                capture_output=True,
                text=True,
            )
            if out.returncode != 0:
                print(out.stderr[-2000:], file=sys.stderr)
                continue
            row = json.loads(out.stdout.strip().splitlines()[-1])
            row["name"] = name
            rows.append(row)
            print(
                f"{name:8s} {dtype:8s} N = {row['particles']:7d}  {row['particle_steps_per_s'] / 1e6:6.2f} M "
                f"particle-steps/s  {row['ms_per_step']:7.1f} ms/step  {row['rebuilds']:3d} rebuilds in "
                f"{row['steps']} steps  peak {row['peak_rss_mib']} MiB",
                flush=True,
            )
    meta = {
        "machine": platform.processor() or platform.machine(),
        "python": platform.python_version(),
    }
    Path(args.out).write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    lines = [
        "| case | dtype | particles | M particle-steps/s | ms/step | rebuilds / steps | peak RSS MiB |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['name']} | {r['dtype']} | {r['particles']} | {r['particle_steps_per_s'] / 1e6:.2f} | "
        f"{r['ms_per_step']} | {r['rebuilds']} / {r['steps']} | {r['peak_rss_mib']} |"
        for r in rows
    ]
    Path(args.out).with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
