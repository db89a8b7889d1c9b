"""The named variants of the deck runs: the tag each results table names
and the overrides of the case it stands for, at each l0 it was run at.

``bridge_scatter.py --variant NAME`` and ``box_deck.py --variant NAME``
run a variant from here, so that its overrides are written once and the
tag cannot name other overrides than the ones run; ``section_as_built.py``
builds the section variants from the same table. (``--set ... --tag``
still runs an unnamed one.)

    EVERY_L0: the overrides hold at any l0 (a numerics setting).
"""

from __future__ import annotations

EVERY_L0 = "every l0"

# tag -> {l0 in mm (or EVERY_L0): overrides, as config.load takes them}
VARIANTS: dict[str, dict] = {
    "flanges as wide as the webs": {3: ("bridge.flange_width=0.003",)},
    "one-layer slab, flanges as wide as the webs": {
        3: ("bridge.flange_width=0.003", "bridge.slab_thickness=0.003"),
    },
    # two l0 thick, so the lattice builds two layers
    "two-layer slab": {
        4: ("bridge.slab_thickness=0.008",),
        6: ("bridge.slab_thickness=0.012",),
        8: ("bridge.slab_thickness=0.016",),
    },
    "positions in float64": {EVERY_L0: ("numerics.positions=float64",)},
    "positions rounded to float32": {
        EVERY_L0: ("numerics.round_positions=float32",),
    },
}


def overrides(tag: str, l0_mm: float) -> tuple[str, ...]:
    """The overrides of variant ``tag`` at l0 = ``l0_mm`` mm; a SystemExit
    naming the variants there are, or the l0s the variant is defined at."""
    if tag not in VARIANTS:
        raise SystemExit(
            f"--variant {tag!r}: no such variant; the variants are "
            + ", ".join(repr(t) for t in VARIANTS)
            + " (experiments/loads/variants.py), or run one with --set and --tag"
        )
    by_l0 = VARIANTS[tag]
    sets = by_l0.get(EVERY_L0, by_l0.get(l0_mm))
    if sets is None:
        raise SystemExit(
            f"--variant {tag!r} is defined at l0 = "
            + ", ".join(f"{k:g}" for k in by_l0)
            + f" mm, not at {l0_mm:g} mm: add its overrides there to variants.py"
        )
    return sets


def sections() -> list[tuple[str, float, tuple[str, ...]]]:
    """The variants that change the section, (tag, l0 in mm, overrides),
    in the table's order."""
    return [
        (tag, l0, sets)
        for tag, by_l0 in VARIANTS.items()
        for l0, sets in by_l0.items()
        if l0 != EVERY_L0
    ]
