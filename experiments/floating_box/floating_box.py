"""Floating box (floating_box_2d, floating_box_3d): equilibrium draft against
Archimedes and the heave period against the one expected from waterplane
stiffness and mass.

Draft = mean free-surface height away from the box (the highest fluid particle
of each l0-wide column between one and 2.5 box widths from it along x, plus
l0/2) minus the box's bottom face (centre of mass - h/2), averaged over the
last quarter of the run. Archimedes: draft = (rho_body / rho0) h. In 3D two
more levels are taken from the columns more than 2 l0 from every wall and
from the box (``far_field_levels``). The bottom face is the centre of mass
minus h/2 while the box floats upright; its largest rotation is recorded
(``tilt_max_deg``). For a box of 0.5 rho0 the centre of mass lies at the
still-water level in any orientation (a plane through the centre halves a
box), so its "draft" tests Archimedes even when it rolls.
Heave period: twice the mean spacing of the zero crossings of z_com minus its
final mean; expected 2 pi sqrt(m / k) with m = rho_body B h and k = rho0 g B
per unit length (added mass neglected; upright box).

    python experiments/floating_box/floating_box.py [--set numerics.l0=0.002 ...]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from emps_jax import analysis, config
from emps_jax.rollout import Simulation
from emps_jax.state import Tag

HERE = Path(__file__).parent


def surface_level(x, l0: float) -> float:
    """Mean height of the highest particle of each l0-wide column of the
    particles x (M, d), plus half a spacing: the free surface, m."""
    vert = x.shape[1] - 1
    cols = np.floor(x[:, :vert] / l0).astype(int)
    keys = cols[:, 0] if vert == 1 else cols[:, 0] * 100_000 + cols[:, 1]
    order = np.lexsort((x[:, vert], keys))
    last = np.r_[keys[order][1:] != keys[order][:-1], True]
    return float(x[:, vert][order][last].mean() + 0.5 * l0)


def zero_pressure_level(z, p) -> tuple[float, float]:
    """Where a straight-line fit of the pressures p (M,) at heights z (M,)
    reaches zero, m, and the fit's slope dp/dz, Pa/m."""
    design = np.vstack([np.ones(len(z)), z]).T
    c, slope = np.linalg.lstsq(design, p, rcond=None)[0]
    return float(-c / slope), float(slope)


def far_from(xy, lo, hi, tank, margin):
    """(...) bool: the points xy (..., 2) lie more than ``margin`` from the
    side walls and from every footprint [lo_k, hi_k] (lo, hi: (B, 2))."""
    ok = np.all((xy > margin) & (xy < np.asarray(tank[:2]) - margin), -1)
    for a, b in zip(lo, hi, strict=True):
        gap = np.maximum(np.maximum(a - xy, xy - b), 0)  # (..., 2)
        ok &= np.hypot(gap[..., 0], gap[..., 1]) > margin
    return ok


def far_levels(x, p, fluid, lo, hi, tank, l0):
    """One 3D frame's still-water levels from the fluid columns more than 2 l0
    from the walls and from every footprint [lo_k, hi_k] (B, 2): the column
    tops (``surface_level``), m; where a line fit of the pressure more than
    3 l0 under them (and 3 l0 above the floor) reaches zero, m; that fit's
    slope dp/dz, Pa/m; and the (N,) mask of the fitted particles."""
    columns = (np.floor(x[:, :2] / l0) + 0.5) * l0
    far = fluid & far_from(columns, lo, hi, tank, 2 * l0)
    top = surface_level(x[far], l0)
    deep = far & (x[:, 2] < top - 3 * l0) & (x[:, 2] > 3 * l0)
    zero, slope = zero_pressure_level(x[deep, 2], p[deep])
    return top, zero, slope, deep


def far_field_levels(frames, fluid, blk, late, cfg) -> dict:
    """3D: ``far_levels`` of the box's ``late`` frames: ``far_top`` and
    ``far_zero_pressure``. Returns {name: (level (F',), box bottom (F',))}, m."""
    l0, tank = cfg.numerics.l0, cfg.scene.tank
    half = 0.5 * (np.asarray(blk.max) - np.asarray(blk.min))
    tops, zeros, bottoms = [], [], []
    for k in np.nonzero(late)[0]:
        com = frames["body_x"][k, 0]
        top, zero, _, _ = far_levels(
            frames["x"][k],
            frames["p"][k],
            fluid,
            [com[:2] - half[:2]],
            [com[:2] + half[:2]],
            tank,
            l0,
        )
        tops.append(top)
        zeros.append(zero)
        bottoms.append(com[2] - half[2])
    bottoms = np.asarray(bottoms)
    return {
        "far_top": (np.asarray(tops), bottoms),
        "far_zero_pressure": (np.asarray(zeros), bottoms),
    }


def run(overrides=(), case="floating_box_2d"):
    cfg = config.load(case, list(overrides))
    sim = Simulation.from_config(cfg)
    frames, stats = sim.run_to_arrays()
    blk = cfg.scene.bodies[0]
    width, height = blk.max[0] - blk.min[0], blk.max[-1] - blk.min[-1]
    rho_ratio = blk.density / cfg.physics.rho0
    vert = sim.params.dim - 1
    t, z, x = frames["t"], frames["body_x"][:, 0, vert], frames["x"]
    fl = sim.particles.tag == Tag.FLUID
    l0 = cfg.numerics.l0
    centre = 0.5 * (blk.min[0] + blk.max[0])
    surface = []
    for xk in x:
        far = (
            fl
            & (np.abs(xk[:, 0] - centre) > width)
            & (np.abs(xk[:, 0] - centre) < 2.5 * width)
        )
        surface.append(surface_level(xk[far], l0))
    surface = np.asarray(surface)
    late = t >= 0.75 * t[-1]
    draft = float(np.mean(surface[late] - (z[late] - 0.5 * height)))
    expected = rho_ratio * height
    levels = {}
    if vert == 2:  # 3D: the level also away from every wall and the box
        levels = far_field_levels(frames, fl, blk, late, cfg)
    tilt = analysis.rotation_angle_deg(frames["body_q"][:, 0])
    dz = z - z[late].mean()
    crossings = t[1:][np.sign(dz[1:]) != np.sign(dz[:-1])]
    period = (
        float(2 * np.mean(np.diff(crossings))) if len(crossings) > 2 else float("nan")
    )
    period_expected = 2 * math.pi * math.sqrt(rho_ratio * height / cfg.physics.g)
    return {
        "l0": l0,
        "particles": sim.n_particles,
        "box_over_l0": round(height / l0),
        "draft": draft,
        "draft_archimedes": expected,
        "draft_error": draft / expected - 1,
        **{
            f"draft_error_{name}": float(np.mean(level - bottom)) / expected - 1
            for name, (level, bottom) in levels.items()
        },
        "tilt_max_deg": float(tilt.max()),
        "heave_period": period,
        "heave_period_expected_no_added_mass": period_expected,
        "wall_s": stats["wall_s"],
        "_t": t,
        "_z": z,
        "_surface": surface,
        "_height": height,
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--case", default="floating_box_2d")
    ap.add_argument("--name", default="", help="suffix of the output files")
    args = ap.parse_args()
    r = run(args.set, args.case)
    public = {k: v for k, v in r.items() if not k.startswith("_")}
    print(json.dumps(public, indent=1))
    stem = ("" if args.case == "floating_box_2d" else f"_{args.case}") + args.name
    (HERE / f"results{stem}.json").write_text(json.dumps(public, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.5), dpi=110)
    ax.plot(
        r["_t"], r["_surface"] - (r["_z"] - 0.5 * r["_height"]), label="draft, E-MPS"
    )
    ax.axhline(r["draft_archimedes"], color="k", ls="--", label="Archimedes")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("draft (m)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(HERE / f"floating_box{stem}.png")


if __name__ == "__main__":
    main()
