"""The checks of tests/test_sharded.py, run in a process of its own with
four forced host devices (XLA_FLAGS must be set before JAX starts).

    python tests/_sharded_checks.py OUT.json
"""

import json
import os
import sys

os.environ["XLA_FLAGS"] = (
    os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4"
)

import jax  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)

from emps_jax import bridge, config, fluid, rollout, sharded  # noqa: E402

STEPS, EVERY = 200, 50
BRIDGE = [
    *bridge.SMALL_VARIANT,
    "output.plot=false",
]
# 2 and 4 slabs for the dam break; the box on 4, the bridge on 2 (each of
# the other counts took CI time and added no new path)
CASES = {
    # name: (case, overrides, {slabs: bounds or None})
    "dam_break": ("lobovsky_2d", ["numerics.l0=0.015"], {2: None, 4: None}),
    # the stabilised scheme's carried density crosses the slabs too
    "stabilised": (
        "lobovsky_2d",
        ["numerics.l0=0.015", "numerics.scheme='stabilised'"],
        {2: None},
    ),
    # the box spans x = 0.155-0.245 m: the boundary at 0.2 cuts it
    "floating_box": (
        "floating_box_2d",
        ["numerics.l0=0.008"],
        {4: [0.1, 0.2, 0.3]},
    ),
    # the deck spans x = 0.212-0.312 m: the boundary at 0.25 cuts it
    "bridge": ("bridge_section_2d", BRIDGE, {2: [0.25]}),
}


def one_device(sim):
    step = fluid.make_step(sim.static, sim.neighbours)
    chunk = jax.jit(
        rollout.make_chunk(step, sim.neighbours, STEPS // EVERY, EVERY, rebuild="moved")
    )
    state, _, _ = chunk(
        sim.params, sim.state, sim.neighbours.allocate(sim.state.particles.x)
    )
    return state


def compare(ref, got) -> dict:
    a, b = ref.particles, got.particles
    out = {
        "dx": float(np.abs(np.asarray(a.x) - np.asarray(b.x)).max()),
        "dv": float(np.abs(np.asarray(a.v) - np.asarray(b.v)).max()),
        "dn": float(np.abs(np.asarray(a.n) - np.asarray(b.n)).max()),
        "tags_equal": bool(np.array_equal(np.asarray(a.tag), np.asarray(b.tag))),
        "steps": int(got.step),
        "error": int(got.error),
    }
    if ref.bodies.x.shape[0]:
        out["body_dx"] = float(
            np.abs(np.asarray(ref.bodies.x) - np.asarray(got.bodies.x)).max()
        )
        out["body_dv"] = float(
            np.abs(np.asarray(ref.bodies.v) - np.asarray(got.bodies.v)).max()
        )
        out["body_momentum"] = np.asarray(got.bodies.v).tolist()
        out["body_momentum_ref"] = np.asarray(ref.bodies.v).tolist()
        out["force_rel"] = float(
            np.abs(np.asarray(ref.force) - np.asarray(got.force)).max()
            / np.abs(np.asarray(ref.force)).max()
        )
    return out


def main(path, most=4):
    """Every check, on up to ``most`` devices (the first ``jax.devices()``)."""
    results = {"devices": [str(d) for d in jax.devices()[:most]]}
    for name, (case, sets, slabs) in CASES.items():
        sim = rollout.Simulation.from_config(config.load(case, sets))
        ref = one_device(sim)
        for n, bounds in slabs.items():
            if n > most:
                continue
            # the 4-slab dam break starts with buffers too small on purpose:
            # the driver must re-run its chunks with larger ones
            small = (
                {"halo": 24, "migrate": 1} if (name, n) == ("dam_break", 4) else None
            )
            run = sharded.ShardedRun(
                sim.static,
                sim.params,
                sim.neighbours,
                n,
                EVERY,
                frames_per_chunk=STEPS // EVERY,
                bounds=bounds,
                first=small,
            )
            got, stats = run.run(sim.state, STEPS // EVERY)
            r = compare(ref, got)
            r["migrated"] = int(np.sum(np.asarray(run.last.migrated)))
            r["halo_rows"] = np.asarray(run.last.halo_rows).tolist()
            r["reallocations"] = stats.reallocations
            results[f"{name}|{n}"] = r
    # refusals: slabs narrower than the halo; more slabs than devices
    try:
        if most >= 4:
            sharded.ShardedRun(
                sim.static,
                sim.params,
                sim.neighbours,
                4,
                EVERY,
                bounds=[0.3, 0.35, 0.6],
            ).start(sim.state)
        results["narrow"] = ""
    except ValueError as e:
        results["narrow"] = str(e)
    too_many = len(jax.devices()) + 1
    try:
        sharded.ShardedRun(sim.static, sim.params, sim.neighbours, too_many, EVERY)
        results["too_few_devices"] = ""
    except ValueError as e:
        results["too_few_devices"] = str(e)
    with open(path, "w") as f:
        json.dump(results, f, indent=1)


if __name__ == "__main__":
    main(sys.argv[1])
