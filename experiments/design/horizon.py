"""How far can a pathwise gradient see? The tangent of the deck load along
the design lever, step by step, against central differences of the load.

The ensemble and lever of ``ensemble.py`` (16 members: 4 heights x 4 jitter
seeds, girder depth at a fixed road level). One forward-mode pass (``jvp``)
carries dF_v/dz for every member and step of a 1000-step held-deck rollout;
four plain rollouts at z = +-0.3 mm and +-1 mm give the central differences
of the same histories. From them, for windows of the first T steps: the
ensemble-mean smooth peak uplift's derivative by AD and by differences, and
the members' median |dF_v/dz| per step (the growth of the tangent).

    python experiments/design/horizon.py [--steps 1000]

Writes results/horizon.json, results/horizon.md and horizon.png here.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import common
import ensemble as E
import jax
import jax.numpy as jnp
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from emps_jax import config  # noqa: E402
from emps_jax import design as D  # noqa: E402

HERE = Path(__file__).parent
STEPS_H = (3e-4, 1e-3)  # m


def timed(f, *a):
    t0 = time.perf_counter()
    out = jax.block_until_ready(f(*a))
    return out, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--seeds", type=int, default=4)
    args = ap.parse_args()
    seeds = list(range(1, args.seeds + 1))
    cfg = config.load("bridge_section_2d", [*common.SETS, f"scene.jitter={E.JITTER}"])
    case = D.prepare_ensemble(
        cfg, [h for h in E.HEIGHTS for _ in seeds], seeds * len(E.HEIGHTS), E.T_START
    )
    design, direction = E.lever(case)
    setup = D.Setup.of(case, args.steps, 25)
    dim = case.family.dim

    def history(d):
        return D.rollout(d, *case.start, setup).force[..., dim - 1]  # (B, T)

    hist = jax.jit(history)
    tangent_of = jax.jit(lambda d, v: jax.jvp(history, (d,), (v,)))
    _, t_compile_fwd = timed(hist, design(0.0))
    f0, t_fwd = timed(hist, design(0.0))
    (_, tangent), t_jvp = timed(tangent_of, design(0.0), direction)
    f0, tangent = np.asarray(f0), np.asarray(tangent)
    diffs = {}
    for h in STEPS_H:
        plus, minus = np.asarray(hist(design(h))), np.asarray(hist(design(-h)))
        diffs[h] = (plus, minus)
    temp = E.OBJ.temperature * case.family.weight
    dt = float(np.asarray(case.params.dt)[0])
    windows = list(range(100, args.steps + 1, 100))
    rows = []

    def j(f, n):
        """Ensemble-mean smooth peak of the first n steps of f (B, T)."""
        return float(np.mean([D.smooth_max(jnp.asarray(fb[:n]), temp) for fb in f]))

    for n in windows:
        weights = jax.nn.softmax(jnp.asarray(f0[:, :n]) / temp, axis=1)
        ad = float(np.mean(np.sum(np.asarray(weights) * tangent[:, :n], axis=1)))
        row = {"steps": n, "ad": ad}
        for h, (plus, minus) in diffs.items():
            fd = (j(plus, n) - j(minus, n)) / (2 * h)
            row[f"fd_{h:g}"] = fd
            row[f"rel_{h:g}"] = abs(fd - ad) / max(abs(ad), 1e-30)
        # the impulse of the push over the first n steps (M g is fixed)
        row["ad_impulse"] = float(np.mean(tangent[:, :n].sum(axis=1)) * dt)
        for h, (plus, minus) in diffs.items():
            fd = float(np.mean((plus[:, :n] - minus[:, :n]).sum(axis=1)) * dt / (2 * h))
            row[f"fd_impulse_{h:g}"] = fd
            row[f"rel_impulse_{h:g}"] = abs(fd - row["ad_impulse"]) / max(
                abs(row["ad_impulse"]), 1e-30
            )
        rows.append(row)
    growth = np.median(np.abs(tangent), axis=0)
    fd_growth = {
        h: np.median(np.abs(p - m) / (2 * h), axis=0) for h, (p, m) in diffs.items()
    }
    out = {
        "case": [*common.SETS, f"scene.jitter={E.JITTER}"],
        "members": case.members,
        "steps": args.steps,
        "dt_s": float(np.asarray(case.params.dt)[0]),
        "t_start_s": E.T_START,
        "lever": "girder depth + dz, clearance - dz (road level held)",
        "windows": rows,
        "median_abs_tangent_per_step": growth.tolist(),
        "median_abs_fd_per_step": {f"{h:g}": g.tolist() for h, g in fd_growth.items()},
        "timing_s": {
            "forward_compile_and_run": t_compile_fwd,
            "forward": t_fwd,
            "jvp_compile_and_run": t_jvp,
        },
    }
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "horizon.json").write_text(json.dumps(out, indent=1))
    (HERE / "results" / "horizon.md").write_text(table(out))
    print(table(out))
    plot(out, HERE / "horizon.png")


def table(out: dict) -> str:
    hs = [f"{h:g}" for h in STEPS_H]
    lines = [
        "# Pathwise derivative against differences, by horizon",
        "",
        f"`python experiments/design/horizon.py`: {out['members']} members, "
        f"{out['steps']} steps of {out['dt_s'] * 1e3:.3f} ms from t = {out['t_start_s']} s; "
        f"lever: {out['lever']}; float64. d/dz of the ensemble-mean smooth peak "
        "uplift (T = 0.2 W) over the first n steps, N/m per m.",
        "",
        "| steps n | AD (jvp) | "
        + " | ".join(f"FD h = {float(h) * 1e3:g} mm | rel. diff." for h in hs)
        + " |",
        "|---|---|" + "---|---|" * len(hs),
    ]
    for r in out["windows"]:
        cells = [f"{r[f'fd_{h}']:.4g} | {100 * r[f'rel_{h}']:.0f} %" for h in hs]
        lines.append(f"| {r['steps']} | {r['ad']:.4g} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "The same for the ensemble-mean uplift impulse over the first n steps, "
        "N s/m per m:",
        "",
        lines[4],
        lines[5],
    ]
    for r in out["windows"]:
        if "ad_impulse" not in r:
            break
        cells = [
            f"{r[f'fd_impulse_{h}']:.4g} | {100 * r[f'rel_impulse_{h}']:.0f} %"
            for h in hs
        ]
        lines.append(
            f"| {r['steps']} | {r['ad_impulse']:.4g} | " + " | ".join(cells) + " |"
        )
    t = out["timing_s"]
    lines += [
        "",
        f"Times (2 CPU cores): forward {t['forward']:.1f} s, jvp (compile included) "
        f"{t['jvp_compile_and_run']:.1f} s.",
        "",
    ]
    return "\n".join(lines)


def plot(out: dict, path: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    ms = np.arange(1, out["steps"] + 1) * out["dt_s"] * 1e3
    ax = axes[0]
    ax.semilogy(ms, out["median_abs_tangent_per_step"], label="AD: |dF_v/dz| (jvp)")
    for h, g in out["median_abs_fd_per_step"].items():
        ax.semilogy(ms, g, alpha=0.7, label=f"FD h = {float(h) * 1e3:g} mm")
    ax.set_xlabel(f"time after t = {out['t_start_s']} s, ms")
    ax.set_ylabel("median over members, N/m per m")
    ax.set_title("sensitivity of the per-step uplift to the girder depth")
    ax.legend(fontsize=8)
    ax = axes[1]
    n = [r["steps"] for r in out["windows"]]
    ax.semilogy(n, [abs(r["ad"]) for r in out["windows"]], "o-", label="|AD|")
    for h in STEPS_H:
        ax.semilogy(
            n,
            [abs(r[f"fd_{h:g}"]) for r in out["windows"]],
            "s--",
            label=f"|FD| h = {h * 1e3:g} mm",
        )
    ax.set_xlabel("window: first n steps")
    ax.set_ylabel("|d J / dz| of the ensemble-mean smooth peak")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)


if __name__ == "__main__":
    main()
