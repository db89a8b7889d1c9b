"""The bridge section and its water as the lattice builds them at each l0.

``scene.build`` puts every particle on one lattice of spacing l0, so a
dimension that is not a whole number of l0 is built to the nearest whole
number (a 5 mm slab is one 8 mm layer at l0 = 8 mm and two 3 mm layers,
6 mm, at 3 mm). The convergence studies (``bridge_convergence.py``,
``bridge_scatter.py``) change the section along with the spacing; this
script says by how much.

    python experiments/loads/section_as_built.py [--l0 8 6 4 3]

Writes results/section_as_built.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import variants

from emps_jax import bridge, config
from emps_jax.state import Tag

OUT = Path(__file__).parent / "results"


def as_built(l0_mm: float, sets: tuple = ()) -> dict:
    """The built deck's and water's dimensions at l0 = ``l0_mm`` mm, in mm
    (``sets``: more overrides of the case, as ``config.load`` takes them)."""
    l0 = l0_mm / 1000
    cfg = config.load("bridge_section_2d", [f"numerics.l0={l0}", *sets])
    _, sp = bridge.scene_of(cfg)
    deck = sp.x[sp.body == sp.body.max()]  # the deck is the last body
    fluid = sp.x[sp.tag == Tag.FLUID]
    b = cfg.bridge
    rows, counts = np.unique(deck[:, 1].round(9), return_counts=True)
    full = counts >= 0.9 * counts.max()  # the slab's rows span the deck
    bottom = deck[:, 1].min()  # the flanges' row, and above it the webs'
    per_girder = [
        np.sum(np.isclose(deck[:, 1], bottom + k * l0)) / b.girders for k in (0, 1)
    ]
    still = fluid[fluid[:, 0] > b.reservoir_length + 0.05]
    reservoir = fluid[fluid[:, 0] < b.reservoir_length - 0.05]
    return {
        "l0": l0_mm,
        "deck particles": len(deck),
        "slab": 1e3 * full.sum() * l0,
        "deck depth": 1e3 * (deck[:, 1].max() - deck[:, 1].min() + l0),
        "deck bottom": 1e3 * (deck[:, 1].min() - l0 / 2),
        "deck width": 1e3 * (deck[:, 0].max() - deck[:, 0].min() + l0),
        "flange width": 1e3 * per_girder[0] * l0,
        "web": 1e3 * per_girder[1] * l0,
        "still water": 1e3 * (still[:, 1].max() + l0 / 2),
        "reservoir": 1e3 * (reservoir[:, 1].max() + l0 / 2),
        "asked": {
            "slab": 1e3 * b.slab_thickness,
            "deck depth": 1e3 * (b.slab_thickness + b.girder_depth),
            "deck bottom": 1e3 * (b.still_water + b.clearance),
            "deck width": 1e3 * b.deck_width,
            "flange width": 1e3 * b.flange_width,
            "web": f"{b.web_layers} layer",
            "still water": 1e3 * b.still_water,
            "reservoir": 1e3 * b.reservoir_height,
        },
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--l0", type=float, nargs="+", default=[8, 6, 4, 3])
    args = ap.parse_args()
    built = [as_built(l0) for l0 in args.l0]
    keys = list(built[0]["asked"])
    lines = [
        "The bridge section of `bridge_section_2d` as built at each l0 "
        "(`section_as_built.py`), mm; the first row is what the case asks for, "
        "the last rows the variants of `bridge_scatter.py`'s tagged rows.",
        "",
        "| l0 | deck particles | " + " | ".join(keys) + " |",
        "|---|---|" + "---|" * len(keys),
        "| asked | | "
        + " | ".join(
            f"{v:g}" if isinstance(v := built[0]["asked"][k], float) else v
            for k in keys
        )
        + " |",
    ]
    varied = [
        (f"{l0:g}, {tag}", as_built(l0, sets)) for tag, l0, sets in variants.sections()
    ]
    for label, r in [(f"{r['l0']:g}", r) for r in built] + varied:
        lines.append(
            f"| {label} | {r['deck particles']} | "
            + " | ".join(f"{r[k]:.4g}" for k in keys)
            + " |"
        )
    (OUT / "section_as_built.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
