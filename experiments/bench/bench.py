"""Throughput of the E-MPS step in dam-break runs, neighbour rebuilds included:
particle-steps per second and peak memory.

Each case runs in its own process (so that peak RSS is its own). Two kinds:

* ``real``: the whole collapse, from rest to T = t sqrt(2g/a) = 2 (front near
  x = 2.6 a), with every rebuild it needs; frames every 0.005 s.
* ``window``: a fixed number of steps from rest, frames every 50 steps. Little
  moves yet, so motion triggers almost no rebuild; the table adds the measured
  cost of one rebuild at the rate seen in a real run of the same dimension
  (steps per rebuild do not depend on resolution, since both dt and the skin
  scale with l0) and prints that projection beside the measured rate.

The default cases are all real runs; ``--window`` adds the window kind (and
``--builder jax-md`` measures with jax-md's own list builder).

The first chunk (compilation) is timed apart. Particle-steps count every
particle in the step (fluid, wall and dummy), as the peers' figures do;
fluid particle-steps, beside them, count the fluid only (the 3D case is
76 % walls and dummies, whose rows the step's passes mostly skip).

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
CASES = [  # name, case, a/l0, steps timed (0: real run to T = 2)
    ("2d_24k", "dam_break_2d", 100, 0),
    ("2d_90k", "dam_break_2d", 200, 0),
    ("3d_100k", "dam_break_3d", 23, 0),
]
WINDOWS = [("2d_90k", "dam_break_2d", 200, 400), ("3d_100k", "dam_break_3d", 23, 100)]


def rebuild_ms(sim) -> float:
    """Wall time of one forced neighbour-list rebuild, ms (best of 3)."""
    import jax

    rebuild = jax.jit(sim.neighbours.rebuild)
    x, nbr = sim.state.particles.x, sim.nbr
    jax.block_until_ready(rebuild(x, nbr))
    best = 1e9
    for _ in range(3):
        t0 = time.perf_counter()
        jax.block_until_ready(rebuild(x, nbr))
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best


def one(
    case: str, a_over_l0: int, steps: int, dtype: str, builder: str, skin=None
) -> dict:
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
        f"numerics.neighbour_builder='{builder}'",
    ] + ([block] if block else [])
    overrides += [] if skin is None else [f"numerics.skin={skin}"]
    cfg = config.load(case, overrides)
    probe = Simulation.from_config(cfg)
    save_dt = 50 * probe.dt if steps else 0.005
    cfg = config.load(case, overrides + [f"time.save_dt={save_dt}"])
    sim = Simulation.from_config(cfg)
    per_chunk = 2 * sim.save_every
    # warm-up chunk: compile and the first frames
    sim.timing = sim.timing._replace(n_frames=2)
    t0 = time.perf_counter()
    sim.run(progress=False)
    compile_s = time.perf_counter() - t0
    r0 = int(sim.state.rebuilds)
    if steps:
        n_frames = 2 + 2 * max(1, steps // per_chunk)
    else:
        t_end = 2.0 / (2 * cfg.physics.g / A) ** 0.5
        n_frames = 2 * round(t_end / save_dt / 2)
    sim.timing = sim.timing._replace(n_frames=n_frames)
    stats = sim.run(progress=False)
    return {
        "case": case,
        "dim": sim.static.dim,
        "dtype": dtype,
        "a_over_l0": a_over_l0,
        "particles": sim.n_particles,
        "fluid": sim.particles.counts["fluid"],
        "steps": stats["steps"],
        "wall_s": round(stats["wall_s"], 2),
        "first_chunk_s": round(compile_s, 1),
        "particle_steps_per_s": round(stats["particle_steps_per_s"]),
        "ms_per_step": round(1e3 * stats["wall_s"] / stats["steps"], 2),
        "kind": "window" if steps else "real",
        "builder": builder,
        "skin": cfg.numerics.skin,
        "rebuilds": int(sim.state.rebuilds) - r0,
        "forced_rebuilds": stats["steps"] // sim.save_every,
        "rebuild_ms": round(rebuild_ms(sim), 1),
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
    ap.add_argument("--window", action="store_true", help="add the window runs")
    ap.add_argument("--builder", default="strips", choices=["strips", "jax-md"])
    ap.add_argument("--skin", type=float, help="Verlet skin in l0 (default: config)")
    ap.add_argument("--dtypes", nargs="+", default=["float32", "float64"])
    ap.add_argument(
        "--append", action="store_true", help="add rows to the results already there"
    )
    ap.add_argument(
        "--only",
        nargs="+",
        help="only these runs, as NAME:KIND:DTYPE (2d_90k:window:float64)",
    )
    ap.add_argument("--out", default=str(HERE / "results.json"))
    ap.add_argument(
        "--table", action="store_true", help="only rewrite the table from the JSON"
    )
    args = ap.parse_args()
    if args.table:
        write(json.loads(Path(args.out).read_text())["rows"], args.out)
        return
    if args.one:
        c, res, steps, dtype = args.one
        print(json.dumps(one(c, int(res), int(steps), dtype, args.builder, args.skin)))
        return
    rows = []
    if args.append and Path(args.out).exists():
        rows = json.loads(Path(args.out).read_text())["rows"]
    cases = CASES + (WINDOWS if args.window or args.only else [])
    if args.quick:
        cases, args.dtypes = [("2d_24k", "dam_break_2d", 100, 600)], ["float32"]
    # float32 first everywhere, so that an interrupted run has the headline rows
    todo = [(d, c) for d in args.dtypes for c in cases]
    if args.only:
        kind = {True: "window", False: "real"}
        todo = [(d, c) for d, c in todo if f"{c[0]}:{kind[c[3] > 0]}:{d}" in args.only]
    for dtype, (name, case, res, steps) in todo:
        out = subprocess.run(
            [sys.executable, __file__, "--one", case, str(res), str(steps), dtype]
            + ["--builder", args.builder]
            + ([] if args.skin is None else ["--skin", str(args.skin)]),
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
            f"{name:8s} {dtype:8s} {row['kind']:6s} N = {row['particles']:7d}  "
            f"{row['particle_steps_per_s'] / 1e6:6.2f} M particle-steps/s  {row['ms_per_step']:7.1f} ms/step  "
            f"{row['rebuilds']} + {row['forced_rebuilds']} rebuilds in {row['steps']} steps "
            f"({row['rebuild_ms']} ms each)  peak {row['peak_rss_mib']} MiB",
            flush=True,
        )
        write(rows, args.out)
    print(Path(args.out).with_suffix(".md").read_text())


def write(rows: list[dict], out: str) -> None:
    """Results so far: JSON and a markdown table beside it."""
    real = [r for r in rows if r["kind"] == "real"]
    interval = {
        (r["dim"], r["dtype"]): r["steps"]
        / max(1, r["rebuilds"] + r["forced_rebuilds"])
        for r in real
    }
    for r in rows:
        same_dim = [v for (d, _), v in interval.items() if d == r["dim"]]
        if r["kind"] == "window" and same_dim:
            # replace the window's forced rebuilds by the real run's rebuild rate
            ms = r["ms_per_step"] - r["rebuild_ms"] * r["forced_rebuilds"] / r["steps"]
            # steps per rebuild: of the real run in this precision, else the other
            every = interval.get((r["dim"], r["dtype"]), same_dim[0])
            ms += r["rebuild_ms"] / every
            r["steps_per_rebuild_real"] = round(every, 1)
            r["projected_ms_per_step"] = round(ms, 2)
            r["projected_particle_steps_per_s"] = round(r["particles"] / ms * 1e3)
    meta = {
        "machine": platform.processor() or platform.machine(),
        "python": platform.python_version(),
    }
    Path(out).write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    lines = [
        "| case | dtype | builder | skin/l0 | run | particles | fluid | M particle-steps/s measured "
        "| M fluid particle-steps/s | ms/step "
        "| rebuilds (motion + frame) / steps | ms per rebuild "
        "| M particle-steps/s at the real-run rebuild rate | peak RSS MiB |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        proj = r.get("projected_particle_steps_per_s")
        proj = (
            f"{proj / 1e6:.2f}"
            if proj
            else ("(measured)" if r["kind"] == "real" else "-")
        )
        lines.append(
            f"| {r['name']} | {r['dtype']} | {r['builder']} | {r.get('skin', 0.6)} "
            f"| {r['kind']} | {r['particles']} | {r['fluid']} "
            f"| {r['particle_steps_per_s'] / 1e6:.2f} "
            f"| {r['particle_steps_per_s'] * r['fluid'] / r['particles'] / 1e6:.2f} "
            f"| {r['ms_per_step']} "
            f"| {r['rebuilds']} + {r['forced_rebuilds']} / {r['steps']} | {r['rebuild_ms']} "
            f"| {proj} | {r['peak_rss_mib']} |"
        )
    Path(out).with_suffix(".md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
