"""Slabs against one device over whole runs: the front of a dam break and
the load on the bridge section's deck, each against the run-to-run spread
of one-device runs whose initial fluid positions differ by round-off.

* ``dam_break``: Martin & Moyce's 2D column (``dam_break_2d``, a/l0 = 10),
  to t = 0.4 s: the largest x of the fluid at every frame (10 ms).
* ``bridge``: the small bridge section of the tests (l0 = 12 mm, tank
  0.5 x 0.3 m), the deck held, to t = 1.0 s: the vertical and horizontal
  fluid load on the deck at every frame (5 ms), N/m.

Spread: two one-device members with every fluid particle moved by up to
1e-10 m (seeded uniform), against the unperturbed run; the slab runs (2
and 4 slabs, 4 forced host devices) against the unperturbed run. Reported:
the largest difference over the run, and the frame where the slab run's
difference first exceeds the members' envelope (none: never).

    python experiments/multi_device/whole_run.py    # results/whole_run.json, .md
"""

from __future__ import annotations

import json
import os
from pathlib import Path

os.environ["XLA_FLAGS"] = (
    os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4"
)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)

from emps_jax import bridge, config, fluid, rollout, sharded  # noqa: E402
from emps_jax.state import Tag  # noqa: E402

HERE = Path(__file__).parent
OUT = HERE / "results"
BRIDGE = [
    *bridge.SMALL_VARIANT,
    "bridge.bearing_capacity=1e6",
    "time.save_dt=0.005",
    "time.t_end=1.0",
    "output.plot=false",
]
CASES = {
    "dam_break": ("dam_break_2d", ["numerics.l0=0.005715", "time.t_end=0.4"]),
    "bridge": ("bridge_section_2d", BRIDGE),
}


def record(state, steps):
    pt = state.particles
    front = jnp.max(jnp.where(pt.tag == Tag.FLUID, pt.x[:, 0], -jnp.inf))
    return {"front": front, "force": state.force}


def one_device(sim, state) -> dict:
    step = fluid.make_step(sim.static, sim.neighbours)
    chunk = jax.jit(
        rollout.make_chunk(
            step,
            sim.neighbours,
            10,
            sim.save_every,
            record_frame=record,
            rebuild="moved",
        )
    )
    got = []
    nbr = sim.neighbours.allocate(state.particles.x)
    rollout.drive(
        chunk,
        sim.params,
        state,
        nbr,
        sim.n_frames,
        10,
        lambda s, e: sim.neighbours.allocate(s.particles.x, e),
        on_output=lambda o: got.append(o["frames"]),
    )
    return {k: np.concatenate([g[k] for g in got]) for k in got[0]}


def slabs(sim, state, n: int) -> dict:
    run = sharded.ShardedRun(
        sim.static, sim.params, sim.neighbours, n, sim.save_every, frames_per_chunk=10
    )
    got = []
    run.run(state, sim.n_frames, on_output=got.append)
    return {
        k: np.concatenate([np.asarray(g[k]) for g in got]) for k in ("front", "force")
    }


def perturbed(state, seed: int, size=1e-10):
    pt = state.particles
    rng = np.random.default_rng(seed)
    kick = rng.uniform(-size, size, pt.x.shape)
    kick[np.asarray(pt.tag) != Tag.FLUID] = 0.0
    return state.replace(particles=pt.replace(x=pt.x + kick))


def signal(name, r) -> np.ndarray:
    """(F, k) what is compared: the front, or the deck's (Fx, Fy)."""
    if name == "dam_break":
        return r["front"][:, None]
    return np.asarray(r["force"])[:, 0, :2]


def main() -> None:
    OUT.mkdir(exist_ok=True)
    results = {}
    for name, (case, sets) in CASES.items():
        sim = rollout.Simulation.from_config(config.load(case, sets))
        base = signal(name, one_device(sim, sim.state))
        members = [
            signal(name, one_device(sim, perturbed(sim.state, s))) for s in (1, 2)
        ]
        envelope = np.max([np.abs(m - base) for m in members], axis=0)  # (F, k)
        row = {
            "particles": sim.n_particles,
            "frames": len(base),
            "scale": float(np.abs(base).max()),
            "members_max_diff": float(envelope.max()),
            "members_mean_diff": float(
                np.mean([np.abs(m - base).mean() for m in members])
            ),
        }
        for n in (2, 4):
            d = np.abs(signal(name, slabs(sim, sim.state, n)) - base)
            over = np.nonzero(np.any(d > envelope, axis=1))[0]
            row[f"slabs_{n}_max_diff"] = float(d.max())
            row[f"slabs_{n}_mean_diff"] = float(d.mean())
            row[f"slabs_{n}_first_over_envelope_frame"] = (
                int(over[0]) if over.size else None
            )
            row[f"slabs_{n}_frames_over_envelope"] = int(over.size)
        results[name] = row
        print(name, json.dumps(row), flush=True)
    (OUT / "whole_run.json").write_text(json.dumps(results, indent=1))
    unit = {"dam_break": "m (front)", "bridge": "N/m (deck load)"}
    lines = [
        "| case | particles | frames | largest value "
        "| one-device members: largest, mean difference "
        "| 2 slabs: largest, mean difference, frames over the members' envelope "
        "| 4 slabs: the same |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        lines.append(
            f"| {name}, {unit[name]} | {r['particles']} | {r['frames']} | {r['scale']:.4g} "
            f"| {r['members_max_diff']:.3g}, {r['members_mean_diff']:.3g} "
            + "".join(
                f"| {r[f'slabs_{n}_max_diff']:.3g}, {r[f'slabs_{n}_mean_diff']:.3g}, "
                f"{r[f'slabs_{n}_frames_over_envelope']} "
                for n in (2, 4)
            )
            + "|"
        )
    (OUT / "whole_run.md").write_text("\n".join(lines) + "\n")
    print((OUT / "whole_run.md").read_text())


if __name__ == "__main__":
    main()
