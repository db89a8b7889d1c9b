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
per unit length (added mass neglected; upright box). The measurement is
``emps_jax.validation.floating_box``; this script records and plots it.

    python experiments/floating_box/floating_box.py [--set numerics.l0=0.002 ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from emps_jax import validation

HERE = Path(__file__).parent


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--case", default="floating_box_2d")
    ap.add_argument("--name", default="", help="suffix of the output files")
    args = ap.parse_args()
    r = validation.floating_box(args.set, args.case)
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
