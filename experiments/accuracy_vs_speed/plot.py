"""Charts and tables of ``sweep.py``'s results: error against wall time for
each study, the Pareto front (the runs no other run beats on both) joined by a
line, and a markdown table per study.

    python experiments/accuracy_vs_speed/plot.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import ticker  # noqa: E402

from emps_jax import analysis  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
import sweep  # noqa: E402  (this folder's sweep.py)

HERE = Path(__file__).parent
G, H = 9.81, 0.3  # gravity (the default physics.g), Lobovsky column height, m
TITLES = {
    "mm": "Martin & Moyce front (RMS of Z, best shift <= 0.25)",
    "lobovsky": "Lobovsky sensor 1 (RMS of p*, tau 3-6.6)",
    "box": "floating box draft (|error| against Archimedes)",
}
RES_NAME = {"mm": "a/l0", "lobovsky": "H/l0", "box": "box/l0"}


def pareto(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points not beaten on both cost and error, by cost."""
    order = sorted(range(len(points)), key=lambda k: points[k])
    front, best = [], np.inf
    for k in order:
        if points[k][1] < best:
            front.append(k)
            best = points[k][1]
    return front


def label(r: dict) -> str:
    tag = f"{r['res']} {'f32' if r['dtype'] == 'float32' else 'f64'}"
    return tag if r["setting"] == "default" else f"{tag} {r['setting']}"


def rms_slow(r: dict, data: dict, seconds: float = 0.04) -> float:
    """RMS of p* against the experiment over tau 3-6.6 after a further
    running mean over ``seconds`` (the stored series is a 10 ms mean): how
    well the slowly varying load level agrees once the E-MPS pressure noise
    is averaged out."""
    tau, p = np.asarray(r["tau"]), np.asarray(r["p_star"])
    dt = (tau[1] - tau[0]) / np.sqrt(G / H)  # frame interval, s
    slow = analysis.running_mean(p, max(1, round(seconds / dt)))
    after = (data["tau"] >= 3.0) & (data["tau"] <= 6.6)
    model = np.interp(data["tau"][after], tau, slow)
    return float(np.sqrt(np.mean((model - data["p_star"][after]) ** 2)))


def main():
    results = json.loads((HERE / "results.json").read_text())
    data = analysis.load_dataset("lobovsky_2014_H300_sensor1.csv")
    for r in results.values():
        if r["study"] == "lobovsky" and "tau" in r:
            r["rms_40ms"] = rms_slow(r, data)
    studies = [s for s in TITLES if any(r["study"] == s for r in results.values())]
    fig, axes = plt.subplots(1, len(studies), figsize=(5.2 * len(studies), 4.2))
    axes = np.atleast_1d(axes)
    md = []
    for ax, study in zip(axes, studies, strict=True):
        rows = [r for r in results.values() if r["study"] == study]
        ok = [r for r in rows if "failed" not in r]
        pts = [(r["wall_s"], r["error"]) for r in ok]
        for r, (x, y) in zip(ok, pts, strict=True):
            colour = "C0" if r["dtype"] == "float64" else "C1"
            marker = "o" if r["setting"] == "default" else "s"
            ax.scatter(x, y, c=colour, marker=marker, s=30, zorder=3)
            ax.annotate(
                label(r), (x, y), fontsize=7, xytext=(3, 3), textcoords="offset points"
            )
        front = pareto(pts)
        ax.plot([pts[k][0] for k in front], [pts[k][1] for k in front], "k--", lw=0.8)
        ax.set_xscale("log")
        ax.xaxis.set_major_locator(ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(ticker.ScalarFormatter())
        ax.xaxis.set_minor_formatter(ticker.NullFormatter())
        failed = [f"{label(r)}: stopped" for r in rows if "failed" in r]
        if failed:
            ax.text(
                0.98,
                0.98,
                "\n".join(failed),
                transform=ax.transAxes,
                ha="right",
                va="top",
                fontsize=7,
                color="C3",
            )
        ax.set_xlabel("wall time, s (2 cores, compilation included)")
        ax.set_ylabel(ok[0]["error_name"] if ok else "error")
        ax.set_title(TITLES[study], fontsize=9)
        ax.grid(alpha=0.3)
        md += [f"### {TITLES[study]}", ""]
        extra = {
            "mm": ["rms_no_shift", "shift"],
            "lobovsky": ["rms_40ms", "impact_tau", "peak_p_star"],
            "box": ["draft_error"],
        }[study]
        md.append(
            f"| {RES_NAME[study]} | dtype | setting | particles | error | "
            + " | ".join(extra)
            + " | wall s | M particle-steps/s | M fluid particle-steps/s | Pareto |"
        )
        md.append("|" + "---|" * (9 + len(extra)))
        on_front = {id(ok[k]) for k in front}
        for r in sorted(
            rows, key=lambda r: (r["setting"] != "default", r["res"], r["dtype"])
        ):
            if "failed" in r:
                md.append(
                    f"| {r['res']} | {r['dtype']} | {r['setting']} | | failed: {r['failed'][:120]} |"
                    + " |" * (len(extra) + 4)
                )
                continue
            rate = r.get("particle_steps_per_s")
            cells = [
                r["res"],
                r["dtype"],
                r["setting"],
                r["particles"],
                f"{r['error']:.3f}",
            ]
            cells += [f"{r[k]:.3f}" for k in extra]
            cells += [f"{r['wall_s']:.1f}", f"{rate / 1e6:.2f}" if rate else "-"]
            # runs from before the sweep recorded it: the count from the scene
            fluid = r.get("fluid") or sweep.fluid_count(r)
            cells.append(f"{rate * fluid / r['particles'] / 1e6:.2f}" if rate else "-")
            cells.append("yes" if id(r) in on_front else "")
            md.append("| " + " | ".join(str(c) for c in cells) + " |")
        md.append("")
    fig.text(
        0.01,
        0.01,
        "circles: default settings; squares: one setting changed; blue float64, orange float32; dashed: Pareto front",
        fontsize=7,
    )
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    fig.savefig(HERE / "accuracy_vs_speed.png", dpi=110)
    (HERE / "results.md").write_text("\n".join(md))
    pressure_curves(results)
    print("\n".join(md))


def pressure_curves(results: dict) -> None:
    """p*(tau) at Lobovsky's sensor 1 for each run at default settings,
    against the experiment's mean curve (and its band where given)."""
    data = analysis.load_dataset("lobovsky_2014_H300_sensor1.csv")
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(
        data["tau"], data["p_star"], "k-", lw=1.6, label="Lobovsky et al. 2014, mean"
    )
    rows = [
        r
        for r in results.values()
        if r["study"] == "lobovsky" and r["setting"] == "default" and "tau" in r
    ]
    for r in sorted(rows, key=lambda r: (r["dtype"], r["res"])):
        style = "-" if r["dtype"] == "float64" else ":"
        ax.plot(r["tau"], r["p_star"], style, lw=0.9, label=f"H/l0 = {label(r)}")
    ax.axvspan(3.0, 6.6, color="0.9", zorder=0, label="RMS window")
    ax.set_xlim(0, 7)
    ax.set_xlabel("tau = t sqrt(g/H)")
    ax.set_ylabel("p / (rho g H), sensor 1")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(HERE / "lobovsky_pressure.png", dpi=110)


if __name__ == "__main__":
    main()
