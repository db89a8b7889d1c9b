"""An optax (adam) design loop: lower the smooth peak uplift of the held deck
over girder depth and overhang, with the deck's top (road level) and its mass
held.

Constraint: the superstructure's mass is held by construction (the design
family keeps every particle's mass), and the road level is held:
clearance = (clearance_0 + depth_0) - depth, so a deeper girder hangs lower.
Bounds (projection after each step): depth_0 +- 4 mm, overhang_0 +- 4 mm.
The objective is the smooth peak uplift (log-mean-exp, T = 0.2 W) over a
600-step rollout from just before the bore hits (``common.py``); the
history's best design and the last one are re-simulated and reported with the
hard maximum of the per-step F_v beside the default section's.

    python experiments/design/optimise.py [--iterations 12] [--lr 5e-4]

Writes results/optimise.json and optimise.png here.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import common
import jax
import jax.numpy as jnp
import matplotlib
import numpy as np
import optax

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from emps_jax import design as D  # noqa: E402

HERE = Path(__file__).parent
BOUND = 4e-3  # m


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--iterations", type=int, default=12)
    ap.add_argument("--lr", type=float, default=5e-4, help="adam step, m")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--temperature", type=float, default=0.2)
    args = ap.parse_args()
    case = common.case()
    d0 = case.default
    top = float(d0.clearance + d0.girder_depth)
    setup = D.Setup.of(case, args.steps, 25)
    obj = D.Objective(temperature=args.temperature)

    def to_design(z):
        depth, overhang = z[0], z[1]
        return D.Design(girder_depth=depth, clearance=top - depth, overhang=overhang)

    def f(z, params0, state0, nbr0):
        return D.objective(to_design(z), params0, state0, nbr0, setup, obj)

    vg = jax.jit(jax.value_and_grad(f, has_aux=True))
    z0 = jnp.asarray([float(d0.girder_depth), float(d0.overhang)])
    lo, hi = z0 - BOUND, z0 + BOUND
    opt = optax.adam(args.lr)
    z, state = z0, opt.init(z0)
    history = []
    for it in range(args.iterations + 1):
        t0 = time.perf_counter()
        (value, aux), g = vg(z, *case.start)
        row = {
            "iteration": it,
            "girder_depth_m": float(z[0]),
            "clearance_m": top - float(z[0]),
            "overhang_m": float(z[1]),
            "smooth_peak_uplift": float(value),
            "peak_uplift": float(aux["peak_uplift"]),
            "peak_horizontal": float(aux["peak_horizontal"]),
            "grad": np.asarray(g).tolist(),
            "fluid_gap_l0": case.family.fluid_gap(to_design(z), case.state),
            "ok": (not bool(aux["overflow"])) and int(aux["error"]) == 0,
            "wall_s": time.perf_counter() - t0,
        }
        history.append(row)
        print(
            f"{it:3d} depth {row['girder_depth_m'] * 1e3:.3f} mm clearance "
            f"{row['clearance_m'] * 1e3:.3f} mm overhang {row['overhang_m'] * 1e3:.3f} mm: "
            f"J {row['smooth_peak_uplift']:.3f}, hard peak {row['peak_uplift']:.3f} N/m "
            f"grad {np.asarray(g)} ({row['wall_s']:.1f} s)"
        )
        if it == args.iterations:
            break
        updates, state = opt.update(g, state, z)
        z = jnp.clip(optax.apply_updates(z, updates), lo, hi)  # projection
    ok = [r for r in history if r["ok"]]
    best = min(ok, key=lambda r: r["smooth_peak_uplift"])
    default = history[0]
    final = history[-1]
    out = {
        "case": common.SETS,
        "t_start_s": common.T_START,
        "steps": args.steps,
        "objective": f"smooth_peak_uplift, T = {args.temperature} W (raw F_v)",
        "constraint": "mass held by construction; road level held: clearance + girder_depth = "
        f"{top:.4f} m; bounds +-{BOUND * 1e3:.0f} mm on depth and overhang",
        "weight_N_per_m": case.family.weight,
        "lr_m": args.lr,
        "history": history,
        "default": default,
        "best": best,
        "final": final,
        "hard_peak_reduction_best": 1 - best["peak_uplift"] / default["peak_uplift"],
        "hard_peak_reduction_final": 1 - final["peak_uplift"] / default["peak_uplift"],
    }
    print(
        f"default hard peak {default['peak_uplift']:.3f} N/m, best (iteration {best['iteration']}) "
        f"{best['peak_uplift']:.3f} N/m ({out['hard_peak_reduction_best']:+.1%} reduction), "
        f"final {final['peak_uplift']:.3f} N/m ({out['hard_peak_reduction_final']:+.1%})"
    )
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "optimise.json").write_text(json.dumps(out, indent=1))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    it = [r["iteration"] for r in history]
    axes[0].plot(
        it, [r["smooth_peak_uplift"] for r in history], "o-", label="smooth peak J"
    )
    axes[0].plot(it, [r["peak_uplift"] for r in history], "s--", label="hard peak F_v")
    axes[0].set_xlabel("adam iteration")
    axes[0].set_ylabel("N/m")
    axes[0].legend()
    for key in ("girder_depth_m", "clearance_m", "overhang_m"):
        axes[1].plot(it, [r[key] * 1e3 for r in history], "o-", label=key[:-2])
    axes[1].set_xlabel("adam iteration")
    axes[1].set_ylabel("mm")
    axes[1].legend()
    fig.suptitle("held-deck smooth peak uplift, road level and mass held")
    fig.tight_layout()
    fig.savefig(HERE / "optimise.png", dpi=110)


if __name__ == "__main__":
    main()
