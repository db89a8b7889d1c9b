"""What one rigid body adds to the cost of a step: the 2D dam break at
N ~ 90k in float32 with and without a box on the bed (400 steps from rest,
after compilation), printed and written to body_cost.json.

    python experiments/bench/body_cost.py
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).parent
A = 0.05715
# a box of 40 x 40 particles (1.8 % of the scene) on the bed at x = 4 a
BODY = "scene.bodies=[{min=[0.2286,0.0],max=[0.24003,0.01143],density=800.0}]"


def one(with_body: bool) -> dict:
    import jax

    from emps_jax import config, fluid, rollout
    from emps_jax.rollout import Simulation

    sets = [
        f"numerics.l0={A / 200}",
        "numerics.dtype=float32",
        "scene.tank=[0.4, 0.1715]",
        "time.t_end=1.0",
        "time.frames_per_chunk=2",
    ] + ([BODY] if with_body else [])
    probe = Simulation.from_config(config.load("dam_break_2d", sets))
    sim = Simulation.from_config(
        config.load("dam_break_2d", sets + [f"time.save_dt={50 * probe.dt}"])
    )
    sim.timing = sim.timing._replace(n_frames=2)
    sim.run(progress=False)  # settles the start and allocates the list
    # the chunk that Simulation.run calls: 2 frames, step loads recorded
    chunk = jax.jit(
        rollout.make_chunk(
            fluid.make_step(sim.static, sim.neighbours),
            sim.neighbours,
            2,
            sim.save_every,
            record_step=lambda s: (s.force, s.torque),
            record_frame=lambda s, steps: rollout.frame_of(
                s, (steps[0].mean(0), steps[1].mean(0))
            ),
        )
    )
    jax.block_until_ready(chunk(sim.params, sim.state, sim.nbr, 2))  # compile
    best = 1e9
    for _ in range(4):
        t0 = time.perf_counter()
        state, nbr, _ = chunk(sim.params, sim.state, sim.nbr, 2)
        jax.block_until_ready(state)
        best = min(best, time.perf_counter() - t0)
    steps = 2 * sim.save_every
    return {
        "body": with_body,
        "particles": sim.n_particles,
        "rigid": sim.particles.counts.get("rigid", 0),
        "ms_per_step": round(1e3 * best / steps, 2),
        "ns_per_particle_step": round(1e9 * best / steps / sim.n_particles, 1),
    }


def main():
    if len(sys.argv) > 1:
        print(json.dumps(one(sys.argv[1] == "1")))
        return
    rows = []
    for flag in ("0", "1", "0", "1"):  # alternate, to see the machine's drift
        out = subprocess.run(
            [sys.executable, __file__, flag], capture_output=True, text=True, check=True
        )
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(rows[-1], flush=True)
    without = min(r["ms_per_step"] for r in rows if not r["body"])
    with_body = min(r["ms_per_step"] for r in rows if r["body"])
    result = {
        "rows": rows,
        "without_ms": without,
        "with_ms": with_body,
        "extra": with_body / without - 1,
    }
    per = {
        b: min(r["ns_per_particle_step"] for r in rows if r["body"] == b)
        for b in (0, 1)
    }
    result["extra_per_particle"] = per[1] / per[0] - 1
    print(
        f"one body adds {100 * result['extra']:.1f} % to the step ({without} -> {with_body} ms, "
        f"best of two runs each), {100 * result['extra_per_particle']:.1f} % per particle-step"
    )
    (HERE / "body_cost.json").write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
