"""The bore as it reaches the deck, at each l0: is the wave the same?

The held-deck runs of ``bridge_scatter.py`` (same case, same overrides,
the same seeds: each run here is that file's member, step for step),
with depth gauges read off the 10 ms frames. A gauge at x counts the fluid
particles whose centres lie within l0 of x and turns the count into an
equivalent depth, h = count l0^2 / (2 l0): the water's area per unit width,
so a splash or an air gap cannot fool it as a free-surface search could.
Beside h, the mean horizontal speed u of those particles.

Gauges upstream of the deck (its upstream face at x = 1.2 m): 0.8, 1.0 and
1.08 m. Per gauge: the bore's arrival (the first frame whose h, in a
running mean of 3 frames, is above the still water by 30 mm, about half
the bore's height: h counts whole particles, l0 / 2 at a time), and the
mean h and u over t = 0.45-0.55 s, the flow at the deck while it is
loaded (the members fail at 0.47-0.53 s, the raw peak near 0.52 s).

    python experiments/loads/bore_at_deck.py [--l0 8 6 4 3] [--members 2]
        [--dtype float32]

Appends to results/bore_at_deck.json; writes results/bore_at_deck.md and
.png (the h histories at 1.0 m).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import store
from bridge_convergence import one
from bridge_scatter import jittered, member_arguments, member_jobs
from section_as_built import as_built

from emps_jax import analysis
from emps_jax.state import Tag

OUT = Path(__file__).parent / "results"
GAUGES = (0.8, 1.0, 1.08)  # m
RISE = 0.030  # m above the still water: the bore has arrived
LOADED = store.LOADED  # s, the mean depth and speed while the deck is loaded


class Gauges:
    """Collects each frame's equivalent depth (m) and mean speed (m/s) at
    ``GAUGES``; an ``on_frames`` callback."""

    def __init__(self, l0: float):
        self.l0, self.step, self.h, self.u = l0, [], [], []

    def __call__(self, frames) -> None:
        for k in range(np.asarray(frames.step).shape[0]):
            x, v = np.asarray(frames.x[k]), np.asarray(frames.v[k])
            fluid = np.asarray(frames.tag[k]) == Tag.FLUID
            hs, us = [], []
            for g in GAUGES:
                near = fluid & (np.abs(x[:, 0] - g) < self.l0)
                hs.append(near.sum() * self.l0 / 2.0)
                us.append(float(v[near, 0].mean()) if near.any() else 0.0)
            self.step.append(int(np.asarray(frames.step[k])))
            self.h.append(hs)
            self.u.append(us)


def gauge_scores(t, h, u, still: float) -> dict:
    """Arrival time (s; None if the bore never comes), and the mean h and
    u over ``LOADED`` (m, m/s), per gauge; t (F,), h, u (F, G)."""
    out = {}
    loaded = (t >= LOADED[0]) & (t <= LOADED[1])
    for k, g in enumerate(GAUGES):
        smooth = analysis.running_mean(h[:, k], 3)
        wet = np.nonzero(smooth > still + RISE)[0]
        out[f"{g:g}"] = {
            "arrival": float(t[wet[0]]) if wet.size else None,
            "h_mean": float(h[loaded, k].mean()),
            "u_mean": float(u[loaded, k].mean()),
        }
    return out


def member(l0_mm, dtype, scheme, jitter, seed, sets=(), tag="") -> dict:
    """``bridge_scatter.member``'s run (``sets``: a variant's overrides,
    named ``tag``) with the depth gauges read from its frames."""
    gauges = Gauges(l0_mm / 1000)
    run = one(l0_mm, dtype, scheme, jittered(sets, jitter, seed), on_frames=gauges)
    t = np.asarray(gauges.step) * run["dt"]  # s
    h, u = np.asarray(gauges.h), np.asarray(gauges.u)
    still = as_built(l0_mm, sets)["still water"] / 1000  # m, as the lattice built it
    return {
        "l0_mm": l0_mm,
        "dtype": dtype,
        "scheme": scheme,
        "jitter": jitter,
        "seed": seed,
        "tag": tag,
        "still_water": still,
        "impulse_over_W_ms": run["momentum"]["0ms"]["impulse_over_W_ms"],
        "peak_uplift": run["momentum"]["0ms"]["peak_uplift"],
        "gauges": gauge_scores(t, h, u, still),
        "t": t.round(4).tolist(),
        "h": h.round(5).tolist(),
        "u": u.round(4).tolist(),
    }


def table(done: dict) -> str:
    """results/bore_at_deck.md: per l0, the members' mean (min-max) of each
    gauge's scores, and the deck's overshoot impulse of the same runs."""
    groups: dict[tuple, list] = {}
    for r in done.values():
        if "failed" not in r:
            key = (r["l0_mm"], r["dtype"], store.scheme_label(r))
            groups.setdefault(key, []).append(r)

    span = store.span
    lines = [
        "The bore reaching the held deck (`bore_at_deck.py`; the members of "
        "`bridge_scatter.py`, step for step): equivalent depth h (fluid area "
        "within l0 of the gauge per unit width) and the fluid's mean speed u, "
        "from 10 ms frames; arrival: h (3-frame running mean) above the still "
        f"water by {RISE * 1e3:g} mm; h and u: means over t = {LOADED[0]:g}-"
        f"{LOADED[1]:g} s, while the deck is loaded. The deck's upstream face is "
        "at x = 1.2 m. Mean (min-max) over the members.",
        "",
        "| l0 mm | dtype | scheme | members | still water mm | gauge x m | arrival s "
        "| h mm | u m/s | deck impulse over F_d, W ms |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (l0, dtype, scheme), rs in sorted(groups.items(), key=lambda kv: -kv[0][0]):
        for g in GAUGES:
            s = [r["gauges"][f"{g:g}"] for r in rs]
            if any(x["arrival"] is None for x in s):
                continue
            lines.append(
                f"| {l0:g} | {dtype} | {scheme} | {len(rs)} "
                f"| {1e3 * rs[0]['still_water']:.0f} | {g:g} "
                f"| {span([x['arrival'] for x in s], '{:.3f}')} "
                f"| {span([1e3 * x['h_mean'] for x in s], '{:.1f}')} "
                f"| {span([x['u_mean'] for x in s], '{:.3f}')} "
                f"| {span([r['impulse_over_W_ms'] for r in rs], '{:.1f}')} |"
            )
    return "\n".join(lines) + "\n"


def chart(done: dict, path: Path) -> None:
    """The h histories at 1.0 m, one colour per l0, float64 dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = GAUGES.index(1.0)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    colours, labelled = {}, set()
    for r in sorted(done.values(), key=lambda r: -r.get("l0_mm", 0)):
        if "failed" in r:
            continue
        l0, dtype = r["l0_mm"], r["dtype"]
        colours.setdefault(l0, f"C{len(colours)}")
        h = 1e3 * np.asarray(r["h"])[:, k]
        label = None if (l0, dtype) in labelled else f"l0 = {l0:g} mm ({dtype})"
        labelled.add((l0, dtype))
        style = "--" if dtype == "float64" else "-"
        ax.plot(r["t"], h, style, color=colours[l0], lw=0.9, label=label)
    ax.set_xlabel("t, s")
    ax.set_ylabel("equivalent depth at x = 1.0 m, mm")
    ax.set_title("the bore 0.2 m upstream of the deck, each member")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    member_arguments(ap, members=2)
    ap.set_defaults(l0=[8, 6, 4, 3], dtype="float32")
    args = ap.parse_args()
    jobs = member_jobs(args)
    done = store.run_all(OUT / "bore_at_deck.json", jobs, member, args.fresh, None)
    (OUT / "bore_at_deck.md").write_text(table(done))
    chart(done, OUT / "bore_at_deck.png")


if __name__ == "__main__":
    main()
