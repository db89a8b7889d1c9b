"""Do the held deck's loads converge when the section itself does not
change with l0? The bridge section's bore on a plain box deck that every
l0 of the study builds exactly.

The I-girder section of ``bridge_convergence.py`` is not the same body at
each l0 (``section_as_built.md``): its webs are one layer, l0 thick; its
8 mm flanges are as narrow as the web down to 4 mm and 9 mm wide at 3 mm;
its 5 mm slab is one layer at 4-8 mm and two (6 mm) at 3 mm; the water
depths round by up to 2 mm. Here every length is a whole number of 8, 6, 4
and 3 mm (a multiple of 24 mm or of 12 mm): a solid deck 192 mm along the
flow and 48 mm deep, its soffit 120 mm above the bed at x = 1.2 m, still
water 72 mm, the reservoir 216 mm high and 0.6 m long, the tank 1.992 x
0.288 m; the deck's weight stays 4 kg/m (W = 39.24 N/m). The deck is built
from the case's one girder with a web and flange the deck's width under a
24 mm slab, so no code path is new. Each l0 is an ensemble of runs whose
fluid start is jittered by 1e-6 l0, as in ``bridge_scatter.py``, and
scored as there (``bridge_convergence.scores``).

    python experiments/loads/box_deck.py [--l0 8 6 4 3] [--members 8]
        [--dtype float32] [--scheme paper]

Appends to results/box_deck.json; ``plot.py`` writes box_deck.md and,
beside the I-girder's members, deck_ensembles.png.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import store
from bridge_scatter import member as scatter_member
from bridge_scatter import member_arguments, member_jobs

OUT = Path(__file__).parent / "results"
WIDTH, SLAB, GIRDER = 0.192, 0.024, 0.024  # m: deck 192 x 48 mm


def box_sets(l0_mm: float) -> tuple[str, ...]:
    """The overrides that make ``bridge_section_2d`` the box deck at l0."""
    l0 = l0_mm / 1000
    layers = round(WIDTH / l0)
    if abs(layers * l0 - WIDTH) > 1e-9 or abs(round(SLAB / l0) * l0 - SLAB) > 1e-9:
        raise ValueError(f"l0 = {l0_mm} mm does not build the box exactly")
    return (
        "scene.tank=[1.992, 0.288]",
        "bridge.reservoir_height=0.216",
        "bridge.still_water=0.072",
        "bridge.clearance=0.048",
        f"bridge.deck_width={WIDTH}",
        f"bridge.slab_thickness={SLAB}",
        f"bridge.girder_depth={GIRDER}",
        "bridge.girders=1",
        f"bridge.web_layers={layers}",
        f"bridge.flange_width={WIDTH}",
        "bridge.flange_layers=1",
        "bridge.overhang=0.0",
    )


def member(l0_mm, dtype, scheme, jitter, seed, sets=(), tag="") -> dict:
    """``bridge_scatter.member`` on the box deck."""
    return scatter_member(
        l0_mm, dtype, scheme, jitter, seed, (*box_sets(l0_mm), *sets), tag
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    member_arguments(ap, members=8, file="box_deck")
    ap.set_defaults(l0=[8, 6, 4, 3], dtype="float32")
    args = ap.parse_args()
    store.run_all(OUT / f"{args.file}.json", member_jobs(args), member, args.fresh)


if __name__ == "__main__":
    main()
