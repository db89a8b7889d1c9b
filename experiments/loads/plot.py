"""Tables and charts of the load studies (``lobovsky.py``,
``bridge_convergence.py``) from their results files.

    python experiments/loads/plot.py

Writes results/lobovsky.md, results/lobovsky.png, results/bridge_convergence.md
and results/bridge_convergence.png (whatever of the two results exists).
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from emps_jax import analysis  # noqa: E402

OUT = Path(__file__).parent / "results"


def lobovsky() -> None:
    path = OUT / "lobovsky.json"
    if not path.exists():
        return
    runs = sorted(
        json.loads(path.read_text()).values(), key=lambda r: (r["res"], r["scheme"])
    )
    lines = [
        "Lobovsky et al. (2014) sensor 1, p* = p / (rho g H), tau 3-6.6, after a 5 ms "
        "running mean (`lobovsky.py`); experiment: peak 2.84, impact tau 2.43.",
        "",
        "| H/l0 | scheme | dtype | particles | RMS | bias | noise (5 ms mean) | noise (per step) "
        "| peak (5 ms) | peak (1 ms) | impact tau | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        if "failed" in r:
            lines.append(
                f"| {r['res']} | {r['scheme']} | {r['dtype']} | failed: {r['failed'][:120]} |"
            )
            continue
        lines.append(
            f"| {r['res']} | {r['scheme']} | {r['dtype']} | {r['particles']} | {r['rms']:.3f} "
            f"| {r['bias']:+.3f} | {r['noise']:.3f} | {r['noise_raw']:.3f} | {r['peak']:.2f} "
            f"| {r['peak_1ms']:.2f} | {r['impact_tau']:.3f} | {r['wall_s']:.0f} |"
        )
    (OUT / "lobovsky.md").write_text("\n".join(lines) + "\n")
    data = analysis.load_dataset("lobovsky_2014_H300_sensor1.csv")
    schemes = sorted({r["scheme"] for r in runs})
    fig, axes = plt.subplots(
        len(schemes), 1, figsize=(8, 3.2 * len(schemes)), sharex=True
    )
    for ax, scheme in zip(np.atleast_1d(axes), schemes, strict=True):
        ax.plot(data["tau"], data["p_star"], "k-", lw=1.5, label="experiment (mean)")
        for r in runs:
            if r["scheme"] == scheme and "failed" not in r:
                ax.plot(r["tau"], r["p_star_5ms"], lw=0.8, label=f"H/l0 = {r['res']}")
        ax.set_title(f"{scheme} scheme, 5 ms running mean")
        ax.set_ylabel("p*")
        ax.set_xlim(2, 7)
        ax.set_ylim(-0.2, 4)
        ax.legend(fontsize=7)
    np.atleast_1d(axes)[-1].set_xlabel("tau = t sqrt(g/H)")
    fig.tight_layout()
    fig.savefig(OUT / "lobovsky.png", dpi=90)


def bridge() -> None:
    path = OUT / "bridge_convergence.json"
    if not path.exists():
        return
    runs = sorted(
        json.loads(path.read_text()).values(),
        key=lambda r: (r["scheme"], r["dtype"], -r["l0_mm"]),
    )
    lines = [
        "Bridge section, default bore, deck held (`bridge_convergence.py`): peak uplift F_v "
        "and peak |F_h| in deck weights W, failure time of F_d = 0.5 W bearings, for the "
        "bearings' low-pass of 0 (raw), 2 and 10 ms; momentum: F of (13); surface: the "
        "surface-integrated fluid pressure minus W.",
        "",
        "| scheme | dtype | l0 mm | particles | estimate | F_v raw | F_v 2 ms | F_v 10 ms "
        "| F_h raw | F_h 2 ms | F_h 10 ms | fails at (raw, 2, 10 ms) s | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def when(s):
        return "held" if s["failed_t"] is None else f"{s['failed_t']:.3f}"

    for r in runs:
        if "failed" in r:
            lines.append(
                f"| {r['scheme']} | {r['dtype']} | {r['l0_mm']:g} | failed: {r['failed'][:120]} |"
            )
            continue
        for est in ("momentum", "surface"):
            s = r[est]
            f = [s[k] for k in ("0ms", "2ms", "10ms")]
            lines.append(
                f"| {r['scheme']} | {r['dtype']} | {r['l0_mm']:g} | {r['particles']} | {est} | "
                + " | ".join(f"{x['peak_uplift']:+.2f}" for x in f)
                + " | "
                + " | ".join(f"{x['peak_horizontal']:.2f}" for x in f)
                + f" | {', '.join(when(x) for x in f)} | {r['wall_s']:.0f} |"
            )
    (OUT / "bridge_convergence.md").write_text("\n".join(lines) + "\n")
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for ax, est in zip(axes, ("momentum", "surface"), strict=True):
        for scheme, mark in (("paper", "o-"), ("stabilised", "s--")):
            for dtype in ("float64", "float32"):
                rs = [
                    r
                    for r in runs
                    if r["scheme"] == scheme and r["dtype"] == dtype and est in r
                ]
                if not rs:
                    continue
                l0 = [r["l0_mm"] for r in rs]
                for key, alpha in (("0ms", 1.0), ("2ms", 0.5)):
                    ax.plot(
                        l0,
                        [r[est][key]["peak_uplift"] for r in rs],
                        mark,
                        alpha=alpha,
                        label=f"{scheme} {dtype} {key}",
                    )
        ax.set_xlabel("l0, mm")
        ax.set_ylabel("peak F_v, W")
        ax.set_title(est)
        ax.invert_xaxis()
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(OUT / "bridge_convergence.png", dpi=90)


if __name__ == "__main__":
    lobovsky()
    bridge()
