"""Gradient of the smooth peak uplift w.r.t. girder depth and clearance against
central finite differences, over a 600-step rollout of the small
bridge_section_2d variant (``common.py``) from just before the bore hits.

Reverse mode (float64 and float32 particles) is set against central
differences (float64) at step sizes h from 1e-4 m to 1e-7 m; the objective is
evaluated at 7 points around the lattice design on two scales: a micro scale
(+-3 um), where the rollout is smooth and FD converges to AD, and the design
scale (+-3 mm).

    python experiments/design/gradient_check.py [--steps 600] [--temperature 0.2]

Writes results/gradient_check.json and gradient_check.png here.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import common
import jax.numpy as jnp
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from emps_jax import design as D  # noqa: E402

HERE = Path(__file__).parent
PARAMS = ("girder_depth", "clearance")
STEPS_H = [1e-4, 3e-5, 1e-5, 3e-6, 1e-6, 3e-7, 1e-7]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--chunk", type=int, default=25)
    ap.add_argument("--temperature", type=float, default=0.2, help="in deck weights")
    args = ap.parse_args()
    case = common.case()
    gap = case.family.fluid_gap(case.default, case.state)
    setup = D.Setup.of(case, args.steps, args.chunk)
    obj = D.Objective(temperature=args.temperature)
    d0 = case.default
    t0 = time.perf_counter()
    (value, aux), grad = D.value_and_grad(setup, obj)(d0, *case.start)
    t_grad = time.perf_counter() - t0
    assert not bool(aux["overflow"]) and int(aux["error"]) == 0, aux
    fwd = D.forward(setup, obj)

    def J(name, dp):
        d = d0.replace(**{name: getattr(d0, name) + dp})
        return float(fwd(d, *case.start)[0])

    out = {
        "case": common.SETS,
        "t_start_s": common.T_START,
        "steps": args.steps,
        "dt_s": case.sim.dt,
        "particles": int(case.state.particles.x.shape[0]),
        "fluid_gap_at_start_l0": gap,
        "objective": f"smooth_peak_uplift (log-mean-exp of raw F_v, T = {args.temperature} W)",
        "weight_N_per_m": case.family.weight,
        "value_N_per_m": float(value),
        "hard_peak_uplift_N_per_m": float(aux["peak_uplift"]),
        "peak_horizontal_N_per_m": float(aux["peak_horizontal"]),
        "grad_compile_and_run_s": t_grad,
        "params": {},
    }
    t0 = time.perf_counter()
    case32 = case.as_dtype(jnp.float32)
    (v32, aux32), g32 = D.value_and_grad(setup, obj)(d0, *case32.start)
    out["float32"] = {"value_N_per_m": float(v32), "time_s": time.perf_counter() - t0}
    micro = np.arange(-3, 4) * 1e-6
    macro = np.arange(-3, 4) * 1e-3
    for name in PARAMS:
        ad = float(getattr(grad, name))
        fd = {h: (J(name, h) - J(name, -h)) / (2 * h) for h in STEPS_H}
        ad32 = float(getattr(g32, name))
        out["params"][name] = {
            "default_m": float(getattr(d0, name)),
            "ad_float64": ad,
            "ad_float32": ad32,
            "float32_rel_error": abs(ad32 - ad) / abs(ad),
            "fd": [
                {"h_m": h, "fd": v, "rel_error": abs(v - ad) / abs(ad)}
                for h, v in fd.items()
            ],
            "micro_dp_m": micro.tolist(),
            "micro_J": [J(name, dp) for dp in micro],
            "macro_dp_m": macro.tolist(),
            "macro_J": [J(name, dp) for dp in macro],
        }
        r = out["params"][name]
        print(
            f"d J / d {name}: AD f64 {ad:.6g} N/m/m, AD f32 {ad32:.6g} (rel err {r['float32_rel_error']:.2e})"
        )
        for row in r["fd"]:
            print(
                f"   FD h = {row['h_m']:.0e} m: {row['fd']:.6g}  rel err {row['rel_error']:.2e}"
            )
    print(
        f"J = {float(value):.4f} N/m (hard peak {float(aux['peak_uplift']):.3f}), f32 J = {float(v32):.4f}"
    )
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "gradient_check.json").write_text(json.dumps(out, indent=1))
    plot(out, HERE / "gradient_check.png")


def plot(out: dict, path: Path) -> None:
    fig, axes = plt.subplots(3, 2, figsize=(10, 11))
    v0 = out["value_N_per_m"]
    for col, name in enumerate(PARAMS):
        r = out["params"][name]
        for row, (key, unit, scale) in enumerate(
            (("micro", "um", 1e6), ("macro", "mm", 1e3))
        ):
            ax = axes[row, col]
            dp = np.asarray(r[f"{key}_dp_m"])
            ax.plot(dp * scale, r[f"{key}_J"], "o-", label="rollout J")
            ax.plot(
                dp * scale, v0 + r["ad_float64"] * dp, "--", label="AD tangent (f64)"
            )
            ax.set_xlabel(f"change of {name}, {unit}")
            ax.set_ylabel("smooth peak uplift J, N/m")
            ax.set_title(f"{name}: {key} scale")
            ax.legend(fontsize=8)
        ax = axes[2, col]
        h = [x["h_m"] for x in r["fd"]]
        ax.loglog(h, [x["rel_error"] for x in r["fd"]], "o-", label="|FD - AD| / |AD|")
        ax.axhline(0.02, color="k", lw=0.8, ls=":", label="2 %")
        ax.axhline(
            r["float32_rel_error"], color="r", lw=0.8, ls="--", label="float32 AD error"
        )
        ax.set_xlabel("central-difference step h, m")
        ax.set_title(f"{name}: FD against AD (f64)")
        ax.legend(fontsize=8)
    fig.suptitle(
        f"{out['steps']} steps from t = {out['t_start_s']} s, {out['particles']} particles; "
        f"J = {v0:.2f} N/m"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
