"""Which layout the sums over neighbour pairs should use for vectors
(``kernels.field_sum``'s ``split``), pass by pass and for the whole step.

* split: each coordinate (and each velocity component) gathered as its own
  (rows, K) array, vectors on pairs kept as d such arrays;
* rows: one gather of (rows, K, d) rows, as the step did before
  (``numerics.pair_layout = "rows"``).

Both sum with one variadic reduction per pass (``kernels.sum_pairs``); what
the step was before either change, ``ab.py`` measures.

For the dam breaks of ``profile.py`` at rest (2D 90 k, 3D 100 k, float32):
each pass alone (predictor = Laplacian + collision guard, number density,
pressure gradient) and one step with the in-step list check (inside a
``lax.scan`` of 10), in either layout; and, for the design studies' bridge section
(2 386 particles, float64), a 400-step design rollout forward and in reverse
mode (``remat="step"``). The variants are timed in turns, several rounds
in one process (best of 3 per round), because this machine's speed drifts
by 30 % within an hour; the table gives the best round and the median.

    python experiments/bench/layout.py   # writes layout.json and layout.md (~8 min)
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from emps_jax import config, fluid, kernels
from emps_jax.rollout import Simulation

sys.path.insert(0, str(Path(__file__).parent))
from profile import (  # noqa: E402  (this folder's profile.py)
    CASES,
    A,
    predictor_pass,
    timed_rounds,
)

HERE = Path(__file__).parent
LAYOUTS = {"split": True, "rows": False}
ROUNDS = 4


def summary(fns: dict, rounds: int = ROUNDS) -> dict:
    """{key: (fn, args, per)} -> {key: (best ms, median ms)} (jitted here)."""
    ms = timed_rounds(
        {k: (jax.jit(f), a, per) for k, (f, a, per) in fns.items()}, rounds
    )
    return {k: (round(min(v), 2), round(float(np.median(v)), 2)) for k, v in ms.items()}


def scene_times(name: str) -> list[dict]:
    case, res, tank, block_set = CASES[name]
    sets = [f"numerics.l0={A / res}", "numerics.dtype=float32", f"scene.tank={tank}"]
    sim = Simulation.from_config(
        config.load(case, sets + ([block_set] if block_set else []))
    )
    st, p, nb = sim.state, sim.params, sim.neighbours
    tag = np.asarray(st.particles.tag)
    moving, pressure = fluid.row_counts(tag)
    x, t = st.particles.x, st.particles.tag
    nbr = nb.allocate(x)
    idx = nbr.idx
    block = fluid.pair_block(p.pair_block)
    v = st.particles.v + 0.01 * jnp.sin(300.0 * x)  # not zero, not uniform
    pr = jnp.abs(x[:, 0]) * 1e3
    fns = {}
    for layout, split in LAYOUTS.items():
        predictor = predictor_pass(p, moving, block, split)

        def density(x, idx, t, split=split):
            return kernels.number_density(
                x, idx[:pressure], t, p.re_density, p.l0, split=split
            )

        def gradient(x, pr, idx, t, split=split):
            return kernels.pressure_gradient(
                x, idx, t, pr, p.re_gradient, p.ref_gradient, p.l0, moving, block, split
            )

        params = dataclasses.replace(p, pair_layout=layout)
        step = fluid.make_step(params, nb, tag, update_list=True)

        def scan(s, n, step=step):
            return lax.scan(lambda c, _: (step(*c), None), (s, n), None, length=10)[0]

        fns[("predictor", layout)] = (predictor, (x, v, idx, t), 1)
        fns[("density", layout)] = (density, (x, idx, t), 1)
        fns[("gradient", layout)] = (gradient, (x, pr, idx, t), 1)
        fns[("step", layout)] = (scan, (st, nbr), 10)
    times = summary(fns)
    rows = []
    for what in ("predictor", "density", "gradient", "step"):
        row = {"case": name, "particles": len(tag), "what": what}
        for layout in LAYOUTS:
            row[f"{layout}_best_ms"], row[f"{layout}_median_ms"] = times[(what, layout)]
        rows.append(row)
        print(row, flush=True)
    return rows


def design_times(steps: int = 400) -> list[dict]:
    jax.config.update("jax_enable_x64", True)
    sys.path.insert(0, str(HERE.parent / "design"))
    import common

    from emps_jax import design as D

    case = common.case()
    obj = D.Objective(temperature=0.05)
    args = (case.default, case.state, case.nbr)
    tag = np.asarray(case.sim.particles.tag)
    fns = {}
    for layout in LAYOUTS:
        params = dataclasses.replace(case.params, pair_layout=layout)
        setup = D.Setup(case.family, params, case.neighbours, steps, 25, "step", tag)

        def f(d, s, nb, setup=setup):
            return D.objective(d, s, nb, setup, obj)[0]

        fns[("forward", layout)] = (f, args, 1)
        fns[("reverse", layout)] = (jax.grad(f), args, 1)
    times = summary(fns, rounds=2)
    rows = []
    for what in ("forward", "reverse"):
        row = {"case": "design rollout", "particles": len(tag), "what": what}
        for layout in LAYOUTS:
            row[f"{layout}_best_ms"], row[f"{layout}_median_ms"] = times[(what, layout)]
        rows.append(row)
        print(row, flush=True)
    return rows


def main():
    rows = [r for name in CASES for r in scene_times(name)] + design_times()
    (HERE / "layout.json").write_text(json.dumps(rows, indent=1))
    lines = [
        "| case | particles | timed | split: best (median) ms | rows: best (median) ms |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        cells = [f"{r[f'{k}_best_ms']} ({r[f'{k}_median_ms']})" for k in LAYOUTS]
        lines.append(
            f"| {r['case']} | {r['particles']} | {r['what']} | "
            + " | ".join(cells)
            + " |"
        )
    (HERE / "layout.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
