"""Where the time of one E-MPS step goes, and what the neighbour builder buys.

For the 2D (90 k) and 3D (100 k) dam breaks at rest, float32: the wall time of
one neighbour rebuild with each builder (``strips``, ``jax-md``), of one step
inside a ``lax.scan`` (without the in-step list check, and with it), and of
each pass alone over the rows it needs (number density, pressure gradient,
predictor = Laplacian + collision guard), each one fused pass over the
whole list (``kernels.field_sum``). Best of 5; the machine's timings
drift by up to 30 % from run to run, so compare within one run.

    python experiments/bench/profile.py   # writes profile.json and profile.md
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from emps_jax import config, fluid, kernels
from emps_jax.rollout import Simulation

HERE = Path(__file__).parent
A = 0.05715
CASES = {
    "2d_90k": ("dam_break_2d", 200, "[0.4, 0.1715]", None),
    "3d_100k": (
        "dam_break_3d",
        23,
        "[0.2286, 0.05715, 0.1715]",
        "scene.fluid=[{min=[0,0,0],max=[0.05715,0.05715,0.1143]}]",
    ),
}


def best_ms(fn, *args, reps: int = 5, per: int = 1) -> float:
    fn = jax.jit(fn)
    jax.block_until_ready(fn(*args))
    best = np.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best / per


def timed_rounds(fns: dict, rounds: int) -> dict:
    """{key: (jitted fn, args, steps per call)} -> {key: [best ms per step of
    each round]}: every function in turn, best of 3 per round, so that the
    machine's drift falls on all alike."""
    for f, a, _ in fns.values():
        jax.block_until_ready(f(*a))
    ms = {k: [] for k in fns}
    for _ in range(rounds):
        for k, (f, a, per) in fns.items():
            best = np.inf
            for _ in range(3):
                t0 = time.perf_counter()
                jax.block_until_ready(f(*a))
                best = min(best, time.perf_counter() - t0)
            ms[k].append(1e3 * best / per)
    return ms


def profile(name: str) -> dict:
    case, res, tank, block = CASES[name]
    overrides = [
        f"numerics.l0={A / res}",
        "numerics.dtype=float32",
        f"scene.tank={tank}",
    ]
    sim = Simulation.from_config(
        config.load(case, overrides + ([block] if block else []))
    )
    st, p, static = sim.state, sim.params, sim.static
    tag = np.asarray(st.particles.tag)
    moving, pressure = fluid.row_counts(tag)
    x, t = st.particles.x, st.particles.tag
    row = {
        "case": name,
        "particles": len(tag),
        "moving": moving,
        "with_pressure": pressure,
    }
    for builder in ("strips", "jax-md"):
        nb = dataclasses.replace(sim.neighbours, builder=builder)
        nbr = nb.allocate(x)
        row[f"rebuild_ms_{builder}"] = round(best_ms(nb.rebuild, x, nbr), 1)
    nb = sim.neighbours
    nbr = nb.allocate(x)
    row["list_width"] = int(nbr.idx.shape[1])
    for update in (False, True):
        step = fluid.make_step(static, nb, update_list=update)

        def scan(prm, s, n, step=step):
            return lax.scan(
                lambda c, _: (step(prm, *c), None), (s, n), None, length=20
            )[0]

        key = "step_ms_with_list_check" if update else "step_ms"
        row[key] = round(best_ms(scan, p, st, nbr, reps=3, per=20), 2)
    idx = nbr.idx
    v = st.particles.v + 0.01
    pr = jnp.abs(x[:, 0]) * 1e3
    # the list and the tags are arguments, not constants that XLA would fold
    row["density_ms"] = round(
        best_ms(
            lambda x, idx, t: kernels.number_density(
                x, idx, t, static.re_density, static.l0, pressure
            ),
            x,
            idx,
            t,
        ),
        2,
    )
    row["gradient_ms"] = round(
        best_ms(
            lambda x, pr, idx, t: kernels.pressure_gradient(
                x, idx, t, pr, static.re_gradient, p.ref_gradient, static.l0, moving
            ),
            x,
            pr,
            idx,
            t,
        ),
        2,
    )
    # the step's predictor sums alone: Laplacian and collision guard over
    # the moving rows (``static.rows``)
    row["predictor_ms"] = round(
        best_ms(
            lambda x, v, idx, t: fluid.predictor_sums(static, p, x, v, t, idx),
            x,
            v,
            idx,
            t,
        ),
        2,
    )
    return row


def main():
    rows = [profile(name) for name in CASES]
    (HERE / "profile.json").write_text(json.dumps(rows, indent=1))
    keys = [
        ("case", "case"),
        ("particles", "particles"),
        ("moving", "moving rows"),
        ("with_pressure", "rows with a list"),
        ("list_width", "list width"),
        ("rebuild_ms_jax-md", "rebuild, jax-md, ms"),
        ("rebuild_ms_strips", "rebuild, strips, ms"),
        ("step_ms", "step, ms"),
        ("step_ms_with_list_check", "step with list check, ms"),
        ("predictor_ms", "predictor pass, ms"),
        ("density_ms", "density pass, ms"),
        ("gradient_ms", "gradient pass, ms"),
    ]
    lines = ["| " + " | ".join(k[1] for k in keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(str(r[k[0]]) for k in keys) + " |" for r in rows]
    (HERE / "profile.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
