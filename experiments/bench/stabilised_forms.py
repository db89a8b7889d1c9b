"""Would cheaper arithmetic for the stabilised remedies meet the 1.3x target?
The stabilised step as it is, with its pass taken row by row as before, and
with two rewrites of its arithmetic, beside the paper step, in turns in one
process (``schemes.py``'s case and timing):

* "pair sums row by row": the stabilised pass as one fused loop over the
  pairs (``kernels.field_sum``, as the paper's passes are), as it was until
  it was taken a column of the list at a time (``kernels.column_sum``);
  and "paper, pair sums by columns": every pass of the paper step taken a
  column at a time;
* "surface treatment by component": ``fluid.surface_treated`` written on
  the d components rather than on (N, d) arrays (bitwise the same result);
* "+ division-free Wendland": the shifting's concentration gradient and
  position divergence from -W'(r) / r = 5 alpha (1 - q/2)^3 / h^2, with no
  division by r (``kernels.concentration_gradient_term`` divides); this
  changes the shift by round-off (about 1e-5 of it in float32), so every
  stabilised result would move as a 1e-6 l0 jitter moves it;
* "+ one division a pair": that, and the MPS weights (4)(5) and the
  gradient's 1/r^2 formed from one 1/r per pair (re/r as re (1/r), 1/r^2 as
  (1/r)^2), the pass then dividing once where it divided three times.

The row-by-row loop that XLA emits for a pass on CPU is scalar: its sums
run over the K neighbours in order, and LLVM does not vectorise a float
sum it may not reorder (``XLA_FLAGS=--xla_dump_to=DIR`` writes the loop's
LLVM IR; the row-by-row stabilised pass's has no vector instruction). A
pair's cost is then the latency and count of its scalar operations. Taken
a column at a time, the loops run over the rows and are vectorised.

None of the rewrites is the package's code: each is patched in while its
step is traced. The step after 10 steps is compared with its scheme's
step as it is.

    python experiments/bench/stabilised_forms.py [--rounds 8]

Writes stabilised_forms.json and stabilised_forms.md beside this file.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from contextlib import contextmanager
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from profile import timed_rounds  # noqa: E402  (this folder's profile.py)

from schemes import case_config, cpu_model, scan_of  # noqa: E402

from emps_jax import fluid, kernels  # noqa: E402
from emps_jax.rollout import Simulation  # noqa: E402

HERE = Path(__file__).parent


def surface_treated_by_component(grad_c, div_r, fluid_rows, surface, dim: int):
    """``fluid.surface_treated`` on the d components of grad_c (N, d)."""
    g = [grad_c[:, k] for k in range(dim)]
    size2 = g[0] * g[0]
    for gk in g[1:]:
        size2 = size2 + gk * gk
    inverse = 1.0 / jnp.sqrt(jnp.maximum(size2, 1e-30))
    normal = [gk * inverse for gk in g]
    along = g[0] * normal[0]
    for gk, nk in zip(g[1:], normal[1:], strict=True):
        along = along + gk * nk
    near = div_r < 0.5 * (surface + dim)
    keep = fluid_rows & (div_r >= surface)
    out = [
        jnp.where(keep, jnp.where(near, gk - along * nk, gk), 0.0)
        for gk, nk in zip(g, normal, strict=True)
    ]
    return jnp.stack(out, axis=1)


def wendland_over_r(pairs, support: float, dim: int):
    """-W'(r) / r of ``kernels.wendland_slope`` without dividing by r,
    over the listed pairs within the support; shaped like pairs.r."""
    h = 0.5 * support
    alpha = 7.0 / (4.0 * math.pi * h**2) if dim == 2 else 21.0 / (16.0 * math.pi * h**3)
    s = 1.0 - pairs.r * (0.5 / h)
    inside = kernels.is_listed(pairs) & (pairs.r < support)
    return jnp.where(inside, (5.0 * alpha / h**2) * (s * s * s), 0.0)


def concentration_gradient(pairs, support: float, dim: int):
    return kernels.scaled(wendland_over_r(pairs, support, dim), pairs.dx)


def position_divergence(pairs, support: float, dim: int):
    return wendland_over_r(pairs, support, dim) * pairs.r2


def _weights_from_inverse(pairs, re: float):
    """(1/r, the inverse computed once; re/r as re times it), shaped like
    pairs.r: what the MPS weights (4)(5) and the gradient's 1/r^2 share."""
    inverse = 1.0 / pairs.r
    return inverse, re * inverse


def gradient_one_division(pairs, p_sum, re: float):
    """``kernels.gradient_term`` with 1/r^2 as (1/r)^2 and re/r as re (1/r)."""
    inverse, re_over_r = _weights_from_inverse(pairs, re)
    w = jnp.where(pairs.r < re, re_over_r - pairs.r / re, 0.0)
    mask = pairs.valid & kernels.pushes(pairs.tag_j)
    coef = jnp.where(mask, p_sum * w * (inverse * inverse), 0.0)
    return kernels.scaled(coef, pairs.dx)


def diffusion_one_division(pairs, dn, fluid_pair, re: float):
    """``kernels.density_diffusion_term`` with re/r as re (1/r)."""
    _, re_over_r = _weights_from_inverse(pairs, re)
    w = jnp.where(pairs.r < re, re_over_r + pairs.r / re - 2.0, 0.0)
    return jnp.where(pairs.valid & fluid_pair, dn * w, 0.0)


# each row: (scheme of schemes.SCHEMES, [(module, name, replacement)])
FORMS = {
    "paper": ("paper", []),
    "paper, pair sums by columns": (
        "paper",
        [(kernels, "field_sum", kernels.column_sum)],
    ),
    "stabilised": ("stabilised", []),
    "stabilised, pair sums row by row": (
        "stabilised",
        [(kernels, "column_sum", kernels.field_sum)],
    ),
    "stabilised, surface treatment by component": (
        "stabilised",
        [(fluid, "surface_treated", surface_treated_by_component)],
    ),
    "stabilised, + division-free Wendland": (
        "stabilised",
        [
            (fluid, "surface_treated", surface_treated_by_component),
            (kernels, "concentration_gradient_term", concentration_gradient),
            (kernels, "position_divergence_term", position_divergence),
        ],
    ),
    "stabilised, + one division a pair": (
        "stabilised",
        [
            (fluid, "surface_treated", surface_treated_by_component),
            (kernels, "concentration_gradient_term", concentration_gradient),
            (kernels, "position_divergence_term", position_divergence),
            (kernels, "gradient_term", gradient_one_division),
            (kernels, "density_diffusion_term", diffusion_one_division),
        ],
    ),
}


@contextmanager
def patched(swaps):
    """The module attributes of ``swaps`` replaced while inside."""
    kept = [(m, name, getattr(m, name)) for m, name, _ in swaps]
    for m, name, new in swaps:
        setattr(m, name, new)
    try:
        yield
    finally:
        for m, name, old in kept:
            setattr(m, name, old)


def built(case: str, form: str):
    """(jitted scan, args, steps, particles) and its state after one call,
    traced with the form's patches in place."""
    scheme, swaps = FORMS[form]
    scan, args, steps, n = scan_of(case, scheme)
    with patched(swaps):
        state, _ = jax.block_until_ready(scan(*args))
    return (scan, args, steps, n), state


def pass_alone(case: str) -> dict:
    """The pass that differs, alone: the paper's gradient pass (2) and the
    stabilised pass as it is, row by row, and with the division-free
    Wendland and one division a pair, on the
    case's particles jittered by 1e-4 l0 (so that no pair sits on the
    lattice), in turns: {name: best ms per call of the rounds}."""
    sim = Simulation.from_config(case_config(case, "stabilised"))
    static, params, pt = sim.static, sim.params, sim.state.particles
    nbr = sim.neighbours.allocate(pt.x)
    noise = jax.random.normal(jax.random.PRNGKey(0), pt.x.shape, pt.x.dtype)
    x = pt.x + 1e-4 * static.l0 * noise
    n, p = fluid.carried_density(static, params, x, nbr.idx, pt)
    calls = {
        "paper gradient pass": (
            [],
            lambda x, n, p, idx: fluid.pressure_gradient(
                static, params, x, p, idx, pt.tag
            ),
        ),
        "stabilised pass": (
            [],
            lambda x, n, p, idx: fluid.stabilised_sums(
                static, params, x, n, p, idx, pt.tag
            ),
        ),
        "stabilised pass, row by row": (
            FORMS["stabilised, pair sums row by row"][1],
            lambda x, n, p, idx: fluid.stabilised_sums(
                static, params, x, n, p, idx, pt.tag
            ),
        ),
        "stabilised pass, division-free Wendland": (
            FORMS["stabilised, + division-free Wendland"][1][1:],
            lambda x, n, p, idx: fluid.stabilised_sums(
                static, params, x, n, p, idx, pt.tag
            ),
        ),
        "stabilised pass, one division a pair": (
            FORMS["stabilised, + one division a pair"][1][1:],
            lambda x, n, p, idx: fluid.stabilised_sums(
                static, params, x, n, p, idx, pt.tag
            ),
        ),
    }
    fns = {}
    for name, (swaps, f) in calls.items():
        g = jax.jit(f)
        with patched(swaps):
            jax.block_until_ready(g(x, n, p, nbr.idx))
        fns[name] = (g, (x, n, p, nbr.idx), 1)
    return {k: min(v) for k, v in timed_rounds(fns, 6).items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", default="2d_90k")
    ap.add_argument("--rounds", type=int, default=8)
    args = ap.parse_args()
    runs = {f: built(args.case, f) for f in FORMS}
    ms = timed_rounds({f: r[0][:3] for f, r in runs.items()}, args.rounds)
    rows = []
    for form in FORMS:
        scheme = FORMS[form][0]
        x = runs[form][1].particles.x
        x_ref = runs[scheme][1].particles.x  # its scheme's step as it is
        rows.append(
            {
                "form": form,
                "best_ms": round(min(ms[form]), 2),
                "median_ms": round(float(np.median(ms[form])), 2),
                "ratio_best": round(min(ms[form]) / min(ms["paper"]), 3),
                "ratio_round_median": round(
                    float(np.median(np.divide(ms[form], ms["paper"]))), 3
                ),
                # after 10 steps, against its scheme's step as it is
                "max_dx_m": None
                if form == scheme
                else float(jnp.max(jnp.abs(x - x_ref))),
            }
        )
        print(rows[-1], flush=True)
    passes = {k: round(v, 2) for k, v in pass_alone(args.case).items()}
    print(passes)
    meta = {
        "passes_best_ms": passes,
        "case": args.case,
        "rounds": args.rounds,
        "particles": runs["paper"][0][3],
        "cores": os.cpu_count(),
        "cpu": cpu_model(),
    }
    (HERE / "stabilised_forms.json").write_text(
        json.dumps({"meta": meta, "rows": rows}, indent=1)
    )
    (HERE / "stabilised_forms.md").write_text(table(rows, meta))
    print(table(rows, meta))


def table(rows: list[dict], meta: dict) -> str:
    lines = [
        f"One step at rest, {meta['case']} ({meta['particles']} particles), "
        f"float32, in turns, {meta['rounds']} rounds (best of 3 each), "
        f"{meta['cores']} cores, {meta['cpu']} "
        "(`python experiments/bench/stabilised_forms.py`). The last column: "
        "the largest position difference after 10 steps from the "
        "step of its scheme as it is.",
        "",
        "| form | best ms | median ms | x paper (best) | "
        "x paper (median of rounds) | max dx after 10 steps, m |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        dx = "" if r["max_dx_m"] is None else f"{r['max_dx_m']:.1e}"
        lines.append(
            f"| {r['form']} | {r['best_ms']} | {r['median_ms']} | "
            f"{r['ratio_best']} | {r['ratio_round_median']} | {dx} |"
        )
    lines += ["", "The pass that differs, alone (best ms of 6 rounds, in turns):", ""]
    lines += [f"- {k}: {v} ms" for k, v in meta["passes_best_ms"].items()]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
