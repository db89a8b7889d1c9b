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
* the pressure gradient pass with a hand-written adjoint (``jax.custom_vjp``)
  that gathers instead of scatter-adding: on a symmetric list (j is in i's
  list when i is in j's), the cotangent of x_a and P_a sums over a's own
  list the terms of the pairs (a, b) and (b, a), with u = m_ba g_b - m_ab g_a
  (g: the output's cotangent, m: each direction's mask), one pass, no
  scatter. Checked against autodiff on a random cotangent.

    python experiments/design/pair_adjoint.py [--repeat 30]

Writes results/pair_adjoint.json and results/pair_adjoint.md. A prototype:
the library's step does not use the hand-written adjoint.
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from pathlib import Path

import common
import jax
import jax.numpy as jnp

from emps_jax import fluid, kernels

HERE = Path(__file__).parent


def best_ms(f, *args, repeat=30) -> float:
    jax.block_until_ready(f(*args))
    walls = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        walls.append(time.perf_counter() - t0)
    return 1e3 * min(walls)


def gradient_sums(rows, re, safe_r, x, p, tag, idx):
    """(2)'s unscaled sum over the first ``rows`` rows, a tuple of d (rows,)."""
    pairs = kernels.pairs_of(x, idx[:rows], tag, safe_r)
    terms = kernels.gradient_term(pairs, p[:rows, None] + p[pairs.j], re)
    return kernels.sum_pairs(tuple(terms))


@functools.partial(jax.custom_vjp, nondiff_argnums=(0, 1, 2))
def gathered_gradient_sums(rows, re, safe_r, x, p, tag, idx):
    """``gradient_sums`` with the gathering adjoint of the module docstring."""
    return gradient_sums(rows, re, safe_r, x, p, tag, idx)


def _forward(rows, re, safe_r, x, p, tag, idx):
    return gradient_sums(rows, re, safe_r, x, p, tag, idx), (x, p, tag, idx)


def _backward(rows, re, safe_r, res, cot):
    x, p, tag, idx = res
    n, r_list = x.shape[0], idx.shape[0]
    pairs = kernels.pairs_of(x, idx, tag, safe_r)
    g = tuple(jnp.zeros(n, c.dtype).at[:rows].set(c) for c in cot)
    live = jnp.arange(n) < rows  # rows whose sum the forward pass made
    m_ab = pairs.valid & kernels.pushes(pairs.tag_j) & live[:r_list, None]
    m_ba = pairs.valid & kernels.pushes(tag[:r_list, None]) & live[pairs.j]
    u = tuple(
        jnp.where(m_ba, c[pairs.j], 0.0) - jnp.where(m_ab, c[:r_list, None], 0.0)
        for c in g
    )
    r = pairs.r
    inside = r < re
    # phi = w_grad(r) / r^2 (eq. 4) and its slope
    phi = jnp.where(inside, re / r**3 - 1.0 / (re * r), 0.0)
    slope = jnp.where(inside, -3.0 * re / r**4 + 1.0 / (re * r * r), 0.0)
    s = p[:r_list, None] + p[pairs.j]
    ud = kernels.dot(u, pairs.dx)
    k1, k2 = s * phi, s * slope / r * ud
    xs = tuple(k1 * uc + k2 * dc for uc, dc in zip(u, pairs.dx, strict=True))
    sums = kernels.sum_pairs((*xs, -phi * ud))
    return jnp.stack(sums[:-1], axis=1), sums[-1], None, None


gathered_gradient_sums.defvjp(_forward, _backward)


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
    step = fluid.make_step(static, case.neighbours, update_list=False, detach_list=True)

    def step_xv(x, v):
        s = state.replace(particles=pt.replace(x=x, v=v))
        out = step(params, s, nbr)[0].particles
        return out.x, out.v, out.p

    def predictor(x, v):
        return fluid.predict(static, params, pt.replace(x=x, v=v), idx)

    def density(x):
        return fluid.density_and_pressure(static, params, x, idx, pt.tag)

    def gradient(x, p):
        return fluid.pressure_gradient(static, params, x, p, idx, pt.tag)

    out = {"particles": int(n), "list_width": int(k), "moving_rows": int(rows)}
    table = []
    for name, f, fargs in (
        ("step", step_xv, (pt.x, pt.v)),
        ("predictor pass (1)(3)", predictor, (pt.x, pt.v)),
        ("number density pass (9)", density, (pt.x,)),
        ("pressure gradient pass (2)", gradient, (pt.x, pt.p)),
    ):
        shapes = jax.eval_shape(f, *fargs)
        cot = jax.tree.map(lambda s: jnp.ones(s.shape, s.dtype), shapes)
        fwd = best_ms(jax.jit(f), *fargs, repeat=rep)
        vjp = best_ms(
            jax.jit(lambda *a, f=f, cot=cot: jax.vjp(f, *a)[1](cot)), *fargs, repeat=rep
        )
        table.append(
            {"what": name, "forward_ms": fwd, "vjp_ms": vjp, "ratio": vjp / fwd}
        )
    j = jnp.minimum(idx, n - 1)
    values = jnp.ones(idx.shape, pt.x.dtype)
    out["scatter_add_ms"] = best_ms(
        jax.jit(lambda v: jnp.zeros(n, v.dtype).at[j].add(v)), values, repeat=rep
    )
    out["gather_ms"] = best_ms(
        jax.jit(lambda y: jnp.sum(y[j], axis=1)), pt.x[:, 0], repeat=rep
    )
    re, safe = static.re_gradient, static.l0
    key = jax.random.PRNGKey(0)
    cot = tuple(
        jax.random.normal(jax.random.fold_in(key, c), (rows,), pt.x.dtype)
        for c in range(pt.x.shape[1])
    )

    def plain(x, p):
        return gradient_sums(rows, re, safe, x, p, pt.tag, idx)

    def hand(x, p):
        return gathered_gradient_sums(rows, re, safe, x, p, pt.tag, idx)

    vjp_plain = jax.jit(lambda x, p: jax.vjp(plain, x, p)[1](cot))
    vjp_hand = jax.jit(lambda x, p: jax.vjp(hand, x, p)[1](cot))
    a, b = vjp_plain(pt.x, pt.p), vjp_hand(pt.x, pt.p)
    out["hand_adjoint_relative_error"] = [
        float(jnp.max(jnp.abs(u - w)) / jnp.max(jnp.abs(u)))
        for u, w in zip(a, b, strict=True)
    ]
    out["gradient_sums_forward_ms"] = best_ms(jax.jit(plain), pt.x, pt.p, repeat=rep)
    out["gradient_sums_vjp_autodiff_ms"] = best_ms(vjp_plain, pt.x, pt.p, repeat=rep)
    out["gradient_sums_vjp_hand_ms"] = best_ms(vjp_hand, pt.x, pt.p, repeat=rep)
    out["passes"] = table
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "pair_adjoint.json").write_text(json.dumps(out, indent=1))
    lines = [
        f"One step's reverse mode, {n} particles, list width {k}, "
        f"{jax.devices()[0].platform}, float64, best of {rep} "
        "(`python experiments/design/pair_adjoint.py`):",
        "",
        "| what | forward ms | vjp (forward + backward) ms | vjp / forward |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| {r['what']} | {r['forward_ms']:.3f} | {r['vjp_ms']:.3f} | {r['ratio']:.2f} |"
        for r in table
    ]
    lines += [
        "",
        f"One scatter-add of a value per listed pair ({n} x {k}) into the particles: "
        f"{out['scatter_add_ms']:.3f} ms; one gather of the same size, summed: "
        f"{out['gather_ms']:.3f} ms.",
        "",
        "The pressure gradient's sums (2) with the hand-written gathering adjoint: "
        f"forward {out['gradient_sums_forward_ms']:.3f} ms, vjp "
        f"{out['gradient_sums_vjp_autodiff_ms']:.3f} ms by autodiff against "
        f"{out['gradient_sums_vjp_hand_ms']:.3f} ms by hand; largest difference of "
        "the cotangents relative to their largest value: "
        + ", ".join(f"{e:.1e}" for e in out["hand_adjoint_relative_error"])
        + " (x, then P).",
    ]
    (HERE / "results" / "pair_adjoint.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
