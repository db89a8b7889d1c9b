"""Production-size 3D runs on one device, fluid-dominated:

- ``spheric``: a SPHERIC Test 2 sized dam break (Kleefsman et al. 2005's
  tank, 3.22 x 1.0 m, a column 1.228 m long and 0.55 m high across its
  width, no obstacle), cut to 0.58 m height (the water stays below it in the
  window);
- ``bridge``: the whole five-span bridge of ``bridge_3d`` at its real span
  lengths (0.6 m, 30 m at full scale, the default of ``config.Bridge``; the
  case file shortens them to 0.2 m), so a 3.0 m wide channel, with the
  default 1:50 deck section (flange 8 mm, piers 40 mm) in place of the
  case's coarse one.

Times a window of steps from rest after a first chunk that compiles, and
reports all-particle and fluid particle-steps per second, one step and one
list rebuild timed alone, peak RSS and the compiled chunk's memory (XLA's
memory analysis: arguments, outputs and temporaries) per particle.

    python experiments/multi_device/big_3d.py [--case spheric|bridge] [--l0 0.0075] \
        [--steps 20] [--dtype float32]

Writes results/big_3d.json (one entry per case|l0|dtype) and big_3d.md
(``--table``: only rewrite the table).
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path

import jax
import numpy as np

from emps_jax import config
from emps_jax.rollout import Simulation

HERE = Path(__file__).parent
OUT = HERE / "results" / "big_3d.json"


def memory_per_particle(sim) -> dict:
    """The compiled chunk's XLA memory analysis, bytes and bytes per particle."""
    args = (sim.params, sim.state, sim.nbr, np.int32(1))
    mem = sim._chunk().lower(*args).compile().memory_analysis()
    if mem is None:
        return {}
    total = (
        mem.argument_size_in_bytes
        + mem.output_size_in_bytes
        + mem.temp_size_in_bytes
        - mem.alias_size_in_bytes
    )
    return {
        "argument_bytes": int(mem.argument_size_in_bytes),
        "output_bytes": int(mem.output_size_in_bytes),
        "temp_bytes": int(mem.temp_size_in_bytes),
        "alias_bytes": int(mem.alias_size_in_bytes),
        "bytes_per_particle": round(total / sim.n_particles, 1),
    }


# each case's file and the settings that make it production-sized
CASES = {
    "spheric": (
        "dam_break_3d",
        [
            "scene.tank=[3.22, 1.0, 0.58]",
            "scene.fluid=[{min=[0,0,0],max=[1.228,1.0,0.55]}]",
            "scene.headroom=0.1",
        ],
    ),
    "bridge": (
        "bridge_3d",
        [
            "scene.tank=[1.0, 3.0, 0.32]",
            "bridge.span_length=0.6",
            "bridge.flange_width=0.008",
            "bridge.pier_length=0.04",
            "bridge.pier_width=0.04",
        ],
    ),
}


def run(case: str, l0: float, steps: int, dtype: str) -> dict:
    every = 10
    case_file, scene_sets = CASES[case]
    sets = scene_sets + [
        f"numerics.l0={l0}",
        f"numerics.dtype={dtype}",
        "time.frames_per_chunk=1",
        "time.t_end=10.0",
        "output.plot=false",
    ]
    probe = Simulation.from_config(config.load(case_file, sets))
    cfg = config.load(case_file, sets + [f"time.save_dt={every * probe.dt}"])
    t0 = time.perf_counter()
    sim = Simulation.from_config(cfg)
    build_s = time.perf_counter() - t0
    counts = sim.particles.counts
    sim.timing = sim.timing._replace(n_frames=1)
    t0 = time.perf_counter()
    sim.run(progress=False)
    first_s = time.perf_counter() - t0
    sim.timing = sim.timing._replace(n_frames=1 + max(1, steps // every))
    stats = sim.run(progress=False)
    n = sim.n_particles
    row = {
        "case": case,
        "l0": l0,
        "dtype": dtype,
        "particles": n,
        "fluid": counts["fluid"],
        "fluid_fraction": round(counts["fluid"] / n, 3),
        "counts": counts,
        "steps": stats["steps"],
        "wall_s": round(stats["wall_s"], 2),
        "s_per_step": round(stats["wall_s"] / stats["steps"], 3),
        "particle_steps_per_s": round(stats["particle_steps_per_s"]),
        "fluid_particle_steps_per_s": round(
            stats["particle_steps_per_s"] * counts["fluid"] / n
        ),
        "rebuilds": stats["rebuilds"],
        "neighbour_capacity": stats["neighbour_capacity"],
        "build_s": round(build_s, 1),
        "first_chunk_s": round(first_s, 1),
        "peak_rss_mib": round(
            resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        ),
        "backend": jax.default_backend(),
        "device": str(jax.devices()[0]),
    }
    row |= split(sim)
    row |= memory_per_particle(sim)
    return row


def split(sim) -> dict:
    """One step (with its in-step list checks) and one forced rebuild, each
    jitted alone, best of 2, s."""
    from emps_jax import fluid

    step = jax.jit(fluid.make_step(sim.static, sim.neighbours))
    rebuild = jax.jit(sim.neighbours.rebuild)
    out = {}
    for name, f, args in (
        ("step_s", step, (sim.params, sim.state, sim.nbr)),
        ("rebuild_s", rebuild, (sim.state.particles.x, sim.nbr)),
    ):
        jax.block_until_ready(f(*args))
        best = 1e9
        for _ in range(2):
            t0 = time.perf_counter()
            jax.block_until_ready(f(*args))
            best = min(best, time.perf_counter() - t0)
        out[name] = round(best, 3)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", choices=list(CASES), default="spheric")
    ap.add_argument("--l0", type=float, default=0.0075)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--dtype", default="float32")
    ap.add_argument("--table", action="store_true")
    args = ap.parse_args()
    if args.table:
        OUT.with_suffix(".md").write_text(table(json.loads(OUT.read_text())))
        return
    row = run(args.case, args.l0, args.steps, args.dtype)
    print(json.dumps(row), flush=True)
    OUT.parent.mkdir(exist_ok=True)
    done = json.loads(OUT.read_text()) if OUT.exists() else {}
    done[f"{args.case}|{args.l0}|{args.dtype}"] = row
    OUT.write_text(json.dumps(done, indent=1))
    OUT.with_suffix(".md").write_text(table(done))


def table(done: dict) -> str:
    lines = [
        "| case | l0, mm | dtype | particles | fluid | s per step (window) | one step alone, s "
        "| one rebuild alone, s | M particle-steps/s | M fluid particle-steps/s "
        "| compiled chunk, bytes per particle | peak RSS, GiB | first chunk (compile), s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in done.values():
        lines.append(
            f"| {r['case']} | {1e3 * r['l0']:g} | {r['dtype']} | {r['particles']} "
            f"| {r['fluid']} ({100 * r['fluid_fraction']:.1f} %) | {r['s_per_step']} "
            f"| {r.get('step_s', '')} | {r.get('rebuild_s', '')} "
            f"| {r['particle_steps_per_s'] / 1e6:.3f} | {r['fluid_particle_steps_per_s'] / 1e6:.3f} "
            f"| {r.get('bytes_per_particle', '')} | {r['peak_rss_mib'] / 1024:.1f} "
            f"| {r['first_chunk_s']} |"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
