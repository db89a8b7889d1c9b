"""Still water in a tank (hydrostatic_2d): bottom pressure against rho g H and
the largest particle speed, over 2 s of simulated time.

Pressures (8) are averaged over the second half of the run and over the
particles away from the side walls: the bottom fluid row (centres l0/2 above the
floor) against rho g (H - l0/2), the first wall layer (l0/2 below) against
rho g (H + l0/2), and their mean, the pressure at the floor face, against rho g H.
Speeds are the largest fluid particle speed per frame. The particles per
l0^2 in the settled bulk (the lattice it starts from holds 1) say how much
denser than the lattice the water has packed. The measurement is
``emps_jax.validation.hydrostatic``; this script records and plots it.

    python experiments/hydrostatic/hydrostatic.py [--set numerics.l0=0.0025 ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from emps_jax import validation

HERE = Path(__file__).parent


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args()
    r = validation.hydrostatic(args.set)
    public = {k: v for k, v in r.items() if not k.startswith("_")}
    print(json.dumps(public, indent=1))
    (HERE / "results.json").write_text(json.dumps(public, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(5.5, 5), dpi=110, sharex=True)
    a1.plot(r["_t"], r["_p_bottom"], label="at the floor, E-MPS")
    a1.axhline(r["p_floor_expected"], color="k", ls="--", label="rho g H")
    a1.set_ylabel("pressure (Pa)")
    a1.legend()
    a2.semilogy(r["_t"], r["_speed"] / np.sqrt(9.81 * r["H"]))
    a2.axhline(0.02, color="k", ls="--", label="2 % of sqrt(gH)")
    a2.set_ylabel("max speed / sqrt(gH)")
    a2.set_xlabel("t (s)")
    a2.legend()
    fig.tight_layout()
    fig.savefig(HERE / "hydrostatic.png")


if __name__ == "__main__":
    main()
