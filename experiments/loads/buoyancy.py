"""A held bridge deck, fully submerged in still water, against Archimedes,
across resolutions: the paper's gradient (2), the corrected gradient
(``numerics.gradient = "corrected"``) and the stabilised scheme.

``emps_jax.validation.submerged_deck`` at each l0: the fluid's mean
vertical force on the held deck over 0.5 s at every step, against
rho g V (V = deck particles x l0^2). The deck's slab is one particle layer
at 4-8 mm and two at 3 mm (the 5 mm slab is built 6 mm thick there,
``section_as_built.py``), its webs one wide.

    python experiments/loads/buoyancy.py [--l0 8 7 6 5 4] [--variants paper corrected ...]
    python experiments/loads/buoyancy.py --explain 6   # where the excess comes from

Appends to results/buoyancy.json (a rerun skips what is there; --fresh
starts over) and writes results/buoyancy.md. ``--explain L0_MM`` runs the
paper's scheme once more with frames every 10 ms and compares, over the
last 0.5 s, the fluid rows just above and just below the slab with the
hydrostatic profile fitted away from the deck (results/buoyancy_explain.json).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import store

from emps_jax import config, validation
from emps_jax.rollout import Simulation
from emps_jax.state import Tag

OUT = Path(__file__).parent / "results"
VARIANTS = {
    "paper": [],
    "corrected": ["numerics.gradient='corrected'"],
    "stabilised": ["numerics.scheme='stabilised'"],
    # the paper's scheme with a slab 18 mm thick: 3 layers at 6 mm, 2 at 8
    "thick slab": ["bridge.slab_thickness=0.018"],
}


def one(l0_mm: float, variant: str) -> dict:
    r = validation.submerged_deck(l0_mm / 1000, VARIANTS[variant])
    return {"l0_mm": l0_mm, "variant": variant, **r}


def table(done: dict) -> str:
    rows = sorted(done.values(), key=lambda r: (-r["l0_mm"], r["variant"]))
    variants = [v for v in VARIANTS if any(r["variant"] == v for r in rows)]
    sizes = sorted({r["l0_mm"] for r in rows}, reverse=True)
    cell = {(r["l0_mm"], r["variant"]): r for r in rows}
    lines = [
        "Held deck, fully submerged: mean vertical fluid force over 0.5 s at every "
        "step against rho g V, in % (float64; `python experiments/loads/buoyancy.py`).",
        "",
        "The slab is one particle layer at 4-8 mm and two at 3 mm "
        "(section_as_built.md). The last columns: the paper scheme's force in "
        "deck weights W, and the pressure summed over the deck's surface "
        "(`fluid.surface_pressure_force`) against rho g V, in %.",
        "",
        "| l0, mm | deck particles | "
        + " | ".join(variants)
        + " | paper, F / W | paper, surface sum |",
        "|---|---|" + "---|" * len(variants) + "---|---|",
    ]
    # the deck's weight W per metre, as the bridge runs compare their loads
    cfg = config.load("bridge_section_2d")
    weight = cfg.bridge.mass_per_length * cfg.physics.g
    for size in sizes:
        any_row = next(
            r for (s, v), r in cell.items() if s == size and v != "thick slab"
        )
        deck = round(any_row["archimedes"] / (1000 * 9.81 * (size / 1000) ** 2))
        values = [
            f"{100 * cell[size, v]['error']:+.1f}"
            if (size, v) in cell and "error" in cell[size, v]
            else "failed"
            if (size, v) in cell
            else ""
            for v in variants
        ]
        paper = cell.get((size, "paper"), {})
        share = f"{paper['force'] / weight:.3f}" if "force" in paper else ""
        summed = (
            f"{100 * paper['surface_error']:+.1f}" if "surface_error" in paper else ""
        )
        lines.append(
            f"| {size:g} | {deck} | " + " | ".join(values) + f" | {share} | {summed} |"
        )
    return "\n".join(lines) + "\n"


def explain(l0_mm: float) -> dict:
    """The fluid beside the slab against hydrostatics (paper scheme)."""
    l0 = l0_mm / 1000
    cfg = config.load(
        "bridge_section_2d",
        validation.submerged_deck_settings(l0) + ["time.save_dt=0.01"],
    )
    sim = Simulation.from_config(cfg)
    frames, _ = sim.run_to_arrays()
    late = frames["t"] >= 0.1
    x, p = frames["x"][late], frames["p"][late]
    fluid = (np.asarray(sim.particles.tag) == Tag.FLUID)[None]
    deck = np.asarray(sim.particles.body) == sim.static.n_bodies - 1
    top = float(sim.particles.x[deck, 1].max())  # the slab's row
    lo, hi = (
        float(sim.particles.x[deck, 0].min()),
        float(sim.particles.x[deck, 0].max()),
    )
    far = fluid & ((x[..., 0] < lo - 0.03) | (x[..., 0] > hi + 0.03))
    far &= (x[..., 1] > 0.02) & (x[..., 1] < 0.17)
    slope, level = np.polyfit(x[..., 1][far], p[far], 1)
    rho_g = cfg.physics.rho0 * cfg.physics.g
    over = fluid & (x[..., 0] > lo + 0.5 * l0) & (x[..., 0] < hi - 0.5 * l0)

    def row(sign):
        gap = sign * (x[..., 1] - top)
        m = over & (gap > 0.5 * l0) & (gap < 1.5 * l0)
        excess = p[m] - (slope * x[..., 1][m] + level)
        return {
            "distance_l0": float(np.mean(gap[m]) / l0),
            "pressure_excess_Pa": float(np.mean(excess)),
        }

    out = {
        "l0_mm": l0_mm,
        "far_field_slope_over_rho_g": float(-slope / rho_g),
        "rho_g_l0_Pa": rho_g * l0,
        "above_slab": row(+1),
        "below_slab": row(-1),
    }
    (OUT / "buoyancy_explain.json").write_text(json.dumps(out, indent=1))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--l0", type=float, nargs="+", default=[8, 7, 6, 5, 4])
    ap.add_argument(
        "--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS)
    )
    ap.add_argument("--fresh", action="store_true")
    ap.add_argument("--explain", type=float, metavar="L0_MM")
    args = ap.parse_args()
    if args.explain:
        print(json.dumps(explain(args.explain), indent=1))
        return
    jobs = {
        f"{l0:g}|{v}": {"l0_mm": l0, "variant": v}
        for l0 in args.l0
        for v in args.variants
    }
    done = store.run_all(OUT / "buoyancy.json", jobs, one, args.fresh)
    done = json.loads((OUT / "buoyancy.json").read_text())
    (OUT / "buoyancy.md").write_text(table(done))
    print(table(done))


if __name__ == "__main__":
    main()
