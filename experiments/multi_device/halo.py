"""What the slabs cost: the halo each slab receives (communication per step)
against the slab count, and the one-device step with and without the
decomposition's hook, in one process.

1. Lobovsky's 2D dam break (H/l0 = 80, 15 820 particles) on 1, 2, 4 and 8
   forced host devices: per slab the halo rows received at each renewal
   (one exchange of them per step), the bytes that makes per step, the
   rows each device steps against the rows it owns, and the particles that
   migrated in 200 steps. On this machine's 2 cores the forced devices
   share the cores, so their times say nothing of scaling and are not
   reported.
2. The one-device step of this code (``fluid.make_step``, partition None)
   against the step as it was before the hook (``git show
   1558078:emps_jax/fluid.py``): whether their jaxprs are equal, and their
   times per step interleaved over 5 rounds (2D dam break, 24 k particles,
   float32, 100 steps a round), in a process of its own without forced
   devices (they split the CPU's threads between them).

    python experiments/multi_device/halo.py      # results/halo.json, halo.md
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HOOK = "--hook" in sys.argv  # part 2, in a process of its own
if not HOOK:  # part 1: eight forced host devices
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=8"
    )

import jax  # noqa: E402
import numpy as np  # noqa: E402

from emps_jax import config, fluid, rollout, sharded  # noqa: E402

HERE = Path(__file__).parent
OUT = HERE / "results"
BEFORE = "1558078"  # the last commit before fluid.make_step's partition hook
STEPS, EVERY = 200, 50


def volume() -> list[dict]:
    jax.config.update("jax_enable_x64", True)
    cfg = config.load("lobovsky_2d", ["numerics.l0=0.00375", "numerics.dtype=float64"])
    sim = rollout.Simulation.from_config(cfg)
    dim = sim.static.dim
    row_bytes = 8 * (2 * dim + 2) + 1 + 4  # x, v, p, n; tag; id
    rows = []
    for n in (1, 2, 4, 8):
        run = sharded.ShardedRun(
            sim.static,
            sim.params,
            sim.neighbours,
            n,
            EVERY,
            frames_per_chunk=STEPS // EVERY,
        )
        run.run(sim.state, STEPS // EVERY)
        last, layout = run.last, run._base
        halo = np.asarray(last.halo_rows)
        rows.append(
            {
                "slabs": n,
                "particles": sim.n_particles,
                "halo_rows_per_slab": halo.tolist(),
                "halo_rows_total": int(halo.sum()),
                "halo_bytes_per_step": int(halo.sum()) * row_bytes,
                # what ppermute moves: each boundary's two H-row buffers, full or not
                "buffer_bytes_per_step": 2 * (n - 1) * layout.halo * row_bytes,
                "halo_capacity": layout.halo,
                "rows_stepped_per_device": layout.rows,
                "capacity_per_device": layout.capacity,
                "reach_m": layout.reach,
                "migrated": int(np.asarray(last.migrated).sum()),
                "bounds": list(layout.bounds),
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    return rows


def _fluid_before():
    src = subprocess.check_output(
        ["git", "show", f"{BEFORE}:emps_jax/fluid.py"], cwd=HERE
    )
    spec = importlib.util.spec_from_loader("emps_jax.fluid_before", loader=None)
    mod = importlib.util.module_from_spec(spec)
    mod.__package__ = "emps_jax"
    exec(compile(src, "fluid_before.py", "exec"), mod.__dict__)
    return mod


def hook_cost() -> dict:
    jax.config.update("jax_enable_x64", False)
    cfg = config.load(
        "dam_break_2d",
        ["numerics.l0=0.0005715", "numerics.dtype=float32", "scene.tank=[0.4, 0.1715]"],
    )
    sim = rollout.Simulation.from_config(cfg)
    nbr = sim.neighbours.allocate(sim.state.particles.x)
    steps = {
        "now": fluid.make_step(sim.static, sim.neighbours),
        "before": _fluid_before().make_step(sim.static, sim.neighbours),
    }
    args = (sim.params, sim.state, nbr)
    jaxprs = {k: str(jax.make_jaxpr(f)(*args)) for k, f in steps.items()}

    def loop(step):
        def body(c, _):
            return step(sim.params, *c), None

        return jax.jit(lambda s, nb: jax.lax.scan(body, (s, nb), None, length=100)[0])

    loops = {k: loop(f) for k, f in steps.items()}
    for f in loops.values():
        jax.block_until_ready(f(sim.state, nbr))
    times = {k: [] for k in loops}
    for _ in range(5):
        for k, f in loops.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(sim.state, nbr))
            times[k].append((time.perf_counter() - t0) / 100 * 1e3)
    out = {
        "particles": sim.n_particles,
        "jaxpr_equal": jaxprs["now"] == jaxprs["before"],
        "ms_per_step": {k: [round(t, 3) for t in v] for k, v in times.items()},
        "best_ratio_now_over_before": round(
            min(times["now"]) / min(times["before"]), 3
        ),
        "median_ratio": round(
            float(np.median(times["now"]) / np.median(times["before"])), 3
        ),
    }
    return out


def table(rows, cost) -> str:
    lines = [
        "Lobovsky 2D dam break, H/l0 = 80, float64, 200 steps; halo rows as",
        "received at the last renewal (each is sent once per step); the",
        "buffers are sent whole (their capacity, padded), which is what moves.",
        "A one-device run steps all 15 820 rows, its passes the moving ones.",
        "",
        "| slabs | particles | halo rows per slab | halo rows in all | halo kB per step "
        "| halo buffer rows per side | kB the buffers move per step "
        "| rows stepped per device | owned capacity per device | migrated in 200 steps |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['slabs']} | {r['particles']} | {r['halo_rows_per_slab']} "
            f"| {r['halo_rows_total']} | {r['halo_bytes_per_step'] / 1e3:.1f} "
            f"| {r['halo_capacity']} | {r['buffer_bytes_per_step'] / 1e3:.1f} "
            f"| {r['rows_stepped_per_device']} | {r['capacity_per_device']} | {r['migrated']} |"
        )
    t = cost["ms_per_step"]
    lines += [
        "",
        f"One-device step, 2D dam break {cost['particles']} particles, float32: "
        f"jaxpr equal to the step before the hook: {cost['jaxpr_equal']}; "
        f"ms per step now {t['now']}, before {t['before']} (interleaved); "
        f"best-of-5 ratio now / before {cost['best_ratio_now_over_before']}, "
        f"median {cost['median_ratio']}.",
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    if HOOK:
        print(json.dumps(hook_cost()))
        return
    OUT.mkdir(exist_ok=True)
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    done = subprocess.run(
        [sys.executable, __file__, "--hook"], env=env, capture_output=True, text=True
    )
    if done.returncode:
        raise SystemExit(done.stderr[-3000:])
    cost = json.loads(done.stdout.strip().splitlines()[-1])
    rows = volume()
    (OUT / "halo.json").write_text(json.dumps({"volume": rows, "hook": cost}, indent=1))
    (OUT / "halo.md").write_text(table(rows, cost))
    print((OUT / "halo.md").read_text())


if __name__ == "__main__":
    sys.exit(main())
