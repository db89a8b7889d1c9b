"""Where reverse mode spends its time in one E-MPS step, and what a
hand-written adjoint of a pair pass saves (issue 19, cheaper reverse mode).

On the design experiments' variant (``common.py``, 2386 particles, float64,
the state just before the bore hits), best of ``--repeat`` calls each:

* the step and each of its three pair passes (predictor (1)(3), number
  density (9), pressure gradient (2)), forward against ``jax.vjp`` (forward
  and backward);
* one scatter-add of a value per listed pair into the particles (what the
  transpose of each gathered coordinate or field costs in the backward) and
  one gather of the same size;
* each pass with the gathering adjoints of ``emps_jax.adjoints``
  (``Static.pair_adjoint``: one pass of gathers over each particle's own
  list instead of the scatter-adds), and their largest difference from
  autodiff's cotangents on a random cotangent.

    python experiments/design/pair_adjoint.py [--repeat 30]

Writes results/pair_adjoint.json and results/pair_adjoint.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import sys
from pathlib import Path

import common
import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).parents[1] / "bench"))
from profile import best_ms  # noqa: E402  (experiments/bench/profile.py)

from emps_jax import fluid  # noqa: E402

HERE = Path(__file__).parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=30)
    args = ap.parse_args()
    rep = args.repeat
    case = common.case()
    params, state, nbr = case.start
    static, pt, idx = case.static, state.particles, nbr.idx
    n, k = idx.shape
    if n != pt.x.shape[0]:
        raise SystemExit("the gathering adjoint needs a list row for every particle")
    rows = static.rows[0] if static.rows else n

    def make_step_xv(st):
        step = fluid.make_step(st, case.neighbours, update_list=False, detach_list=True)

        def step_xv(x, v):
            s = state.replace(particles=pt.replace(x=x, v=v))
            out = step(params, s, nbr)[0].particles
            return out.x, out.v, out.p

        return step_xv

    def step_xv(st, x, v):
        return make_step_xv(st)(x, v)

    def predictor(st, x, v):
        return fluid.predict(st, params, pt.replace(x=x, v=v), idx)

    def density(st, x):
        return fluid.density_and_pressure(st, params, x, idx, pt.tag)

    def gradient(st, x, p):
        return fluid.pressure_gradient(st, params, x, p, idx, pt.tag)

    out = {"particles": int(n), "list_width": int(k), "moving_rows": int(rows)}
    gathering = dataclasses.replace(static, pair_adjoint=True)
    key = jax.random.PRNGKey(0)
    table = []
    for name, f, fargs in (
        ("step", step_xv, (pt.x, pt.v)),
        ("predictor pass (1)(3)", predictor, (pt.x, pt.v)),
        ("number density pass (9)", density, (pt.x,)),
        ("pressure gradient pass (2)", gradient, (pt.x, pt.p)),
    ):
        shapes = jax.eval_shape(functools.partial(f, static), *fargs)
        cot = jax.tree.map(lambda s: jax.random.normal(key, s.shape, s.dtype), shapes)
        row = {"what": name}
        grads = {}
        for label, st in (("autodiff", static), ("gather", gathering)):
            g = functools.partial(f, st)
            vjp = jax.jit(lambda *a, g=g, cot=cot: jax.vjp(g, *a)[1](cot))
            grads[label] = vjp(*fargs)
            row[f"vjp_{label}_ms"] = best_ms(vjp, *fargs, reps=rep)
        row["forward_ms"] = best_ms(
            jax.jit(functools.partial(f, static)), *fargs, reps=rep
        )
        row["gather_relative_difference"] = max(
            float(jnp.max(jnp.abs(u - w)) / max(float(jnp.max(jnp.abs(u))), 1e-300))
            for u, w in zip(
                jax.tree.leaves(grads["autodiff"]),
                jax.tree.leaves(grads["gather"]),
                strict=True,
            )
        )
        table.append(row)
    j = jnp.minimum(idx, n - 1)
    values = jnp.ones(idx.shape, pt.x.dtype)
    out["scatter_add_ms"] = best_ms(
        jax.jit(lambda v: jnp.zeros(n, v.dtype).at[j].add(v)), values, reps=rep
    )
    out["gather_ms"] = best_ms(
        jax.jit(lambda y: jnp.sum(y[j], axis=1)), pt.x[:, 0], reps=rep
    )
    out["passes"] = table
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "pair_adjoint.json").write_text(json.dumps(out, indent=1))
    lines = [
        f"One step's reverse mode, {n} particles, list width {k}, "
        f"{jax.devices()[0].platform}, float64, best of {rep} "
        "(`python experiments/design/pair_adjoint.py`):",
        "",
        "| what | forward ms | vjp, autodiff, ms | vjp, gathering adjoints, ms "
        "| autodiff / forward | gathering / forward | largest difference, relative |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['what']} | {r['forward_ms']:.3f} | {r['vjp_autodiff_ms']:.3f} "
        f"| {r['vjp_gather_ms']:.3f} | {r['vjp_autodiff_ms'] / r['forward_ms']:.2f} "
        f"| {r['vjp_gather_ms'] / r['forward_ms']:.2f} "
        f"| {r['gather_relative_difference']:.1e} |"
        for r in table
    ]
    lines += [
        "",
        f"One scatter-add of a value per listed pair ({n} x {k}) into the particles: "
        f"{out['scatter_add_ms']:.3f} ms; one gather of the same size, summed: "
        f"{out['gather_ms']:.3f} ms.",
    ]
    (HERE / "results" / "pair_adjoint.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
