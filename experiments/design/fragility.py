"""Fragility curve: the probability that the bearings fail against the wave
height, from one vmapped batch of reservoir heights.

Every member of the batch (``emps_jax.batch.WaveBatch``, the small
bridge_section_2d variant of ``common.py``, l0 = 8 mm, from t = 0) holds the
deck on bearings of infinite capacity, so that its peak net uplift while held
(F_v of (16), the bearings' low-pass filtered load, ``bridge.filter_time``)
is read over the whole run from ``state.bearings.peak_uplift``. With the
capacity F_d lognormal (median ``--median`` and log-standard deviation
``--beta``, in deck weights W = M g),

    P_fail(h0) = P(F_d < peak F_v(h0)) = Phi(ln(peak / median) / beta)

for peak > 0 (0 where the deck only presses on its bearings). The bore height
above still water (Stoker, ``analysis.dam_break_bore``) is given beside h0.

    python experiments/design/fragility.py [--count 8] [--t-end 0.4]
        [--median 0.5] [--beta 0.4]

Writes results/fragility.json and results/fragility.png here.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import common
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from emps_jax import analysis, batch, config  # noqa: E402

HERE = Path(__file__).parent


def curve(result: batch.BatchResult, median: float, beta: float, h1: float) -> dict:
    """The fragility table of a batch: h0, bore height, peak uplift (N and
    W) and P_fail per member, and a fine P_fail(h0) curve interpolated
    linearly in the peak between members."""
    w = result.weight
    peak_w = result.peak_uplift / w
    bore = [analysis.dam_break_bore(h, h1)["h_m"] - h1 for h in result.heights]
    h_fine = np.linspace(result.heights[0], result.heights[-1], 200)
    peak_fine = np.interp(h_fine, result.heights, peak_w)
    return {
        "h0_m": result.heights.tolist(),
        "bore_height_m": [float(b) for b in bore],
        "peak_uplift_N_per_m": result.peak_uplift.tolist(),
        "peak_uplift_W": peak_w.tolist(),
        "peak_horizontal_W": (result.peak_horizontal / w).tolist(),
        "p_fail": batch.fragility(peak_w, median, beta).tolist(),
        "fine_h0_m": h_fine.tolist(),
        "fine_p_fail": batch.fragility(peak_fine, median, beta).tolist(),
    }


def plot(table: dict, median: float, beta: float, path: Path) -> None:
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    h = np.asarray(table["h0_m"])
    a.plot(h, table["peak_uplift_W"], "o-", label="peak net uplift F_v (filtered)")
    a.axhline(median, color="k", ls="--", lw=0.8, label=f"median F_d = {median} W")
    a.axhline(0, color="grey", lw=0.5)
    a.set_xlabel("reservoir height h0, m")
    a.set_ylabel("F_v / W")
    a.legend(fontsize=8)
    a.set_title("peak uplift while held (one vmapped batch)")
    b.plot(table["fine_h0_m"], table["fine_p_fail"], "-", color="C1")
    b.plot(h, table["p_fail"], "o", color="C1", label="members")
    b.set_xlabel("reservoir height h0, m")
    b.set_ylabel("P(bearing failure)")
    b.set_ylim(-0.02, 1.02)
    b.set_title(f"fragility, F_d lognormal (median {median} W, beta {beta})")
    top = b.secondary_xaxis(
        "top",
        functions=(
            lambda x: np.interp(x, h, table["bore_height_m"]),
            lambda y: np.interp(y, table["bore_height_m"], h),
        ),
    )
    top.set_xlabel("bore height above still water, m (Stoker)")
    b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--count", type=int, default=8, help="wave heights in the batch")
    ap.add_argument("--lo", type=float, default=0.12, help="lowest h0, m")
    ap.add_argument("--hi", type=float, default=0.26, help="tallest h0, m")
    ap.add_argument("--t-end", type=float, default=0.4, help="s")
    ap.add_argument("--median", type=float, default=0.5, help="median F_d, W")
    ap.add_argument("--beta", type=float, default=0.4, help="dispersion of ln F_d")
    ap.add_argument("--sets", nargs="*", default=[], help="extra config overrides")
    ap.add_argument("--out", default=str(HERE / "results"))
    args = ap.parse_args()
    cfg = config.load("bridge_section_2d", [*common.SETS, *args.sets])
    heights = np.linspace(args.lo, args.hi, args.count)
    wb = batch.WaveBatch.build(cfg, heights)
    n_steps = round(args.t_end / wb.dt)
    print(
        f"{args.count} members of N = {wb.n_particles}, {n_steps} steps "
        f"(dt = {wb.dt:.4g} s)"
    )
    t0 = time.perf_counter()
    result = wb.run(n_steps, 500)
    print(f"batch: {time.perf_counter() - t0:.1f} s, {result.rebuilds} rebuilds")
    table = curve(result, args.median, args.beta, cfg.bridge.still_water)
    for h, bore, p, pf in zip(
        table["h0_m"],
        table["bore_height_m"],
        table["peak_uplift_W"],
        table["p_fail"],
        strict=True,
    ):
        print(
            f"h0 = {h:.3f} m (bore {bore:.3f} m): peak F_v = {p:+.3f} W, P_fail = {pf:.3f}"
        )
    out = Path(args.out)
    out.mkdir(exist_ok=True)
    record = {
        "case": [*common.SETS, *args.sets],
        "t_end_s": args.t_end,
        "steps": n_steps,
        "dt_s": wb.dt,
        "particles_padded": wb.n_particles,
        "signal": f"bearings' filtered load, filter_time = {cfg.bridge.filter_time} s",
        "capacity_median_W": args.median,
        "capacity_beta": args.beta,
        "weight_N_per_m": float(result.weight[0]),
        "wall_s": result.wall_s,
        "errors": result.error.tolist(),
        **table,
    }
    (out / "fragility.json").write_text(json.dumps(record, indent=1))
    plot(table, args.median, args.beta, out / "fragility.png")
    print("wrote", out / "fragility.json", out / "fragility.png")


if __name__ == "__main__":
    main()
