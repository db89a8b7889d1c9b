"""What one Lobovsky ensemble member costs in each scheme, timed side by
side: a member of ``lobovsky.py`` (``lobovsky.member_sets``: float64, every
fluid particle jittered by 1e-6 l0, seed 1, its probes), the paper scheme's
and then the stabilised scheme's, in one process, ``--rounds`` times in
turns.

The members' own ``wall_s`` in results/lobovsky_members.json were taken
in different sessions, on machines whose speed differs (at H/l0 = 160 the
paper scheme's members took 559-917 s, the stabilised scheme's, in later
sessions, 1724-2161 s). Only times taken in turns compare the schemes.
Each row also gives the neighbour-list rebuilds, the list's reallocations
and its final width: a scheme that moved particles further would rebuild
more often.

    python experiments/loads/member_cost.py --res 80            # ~10 min
    python experiments/loads/member_cost.py --res 160 --t-end 0.1

Writes results/member_cost_<res>.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import lobovsky
import store

HERE = Path(__file__).parent
SCHEMES = ("paper", "stabilised")


def one(res: int, scheme: str, t_end: float) -> dict:
    """One member (seed 1) of ``scheme`` at H/l0 = res, run to ``t_end`` s:
    its run statistics (``Simulation.run``'s dict) and the particle
    count."""
    _, sets = lobovsky.member_sets(res, seed=1, jitter=1e-6)
    _, sim, stats, _, _ = store.probed_run(
        "lobovsky_2d", scheme, "float64", [*sets, f"time.t_end={t_end}"]
    )
    return stats | {"particles": sim.n_particles}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--res", type=int, default=80, help="H/l0")
    ap.add_argument("--t-end", type=float, default=1.2, help="s (the case's: 1.2)")
    ap.add_argument("--rounds", type=int, default=1)
    args = ap.parse_args()
    rows = [
        "| round | scheme | particles | steps | wall s | particle-steps/s | "
        "rebuilds | reallocations | list width | wall / paper's |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for rnd in range(1, args.rounds + 1):
        paper_wall = None
        for scheme in SCHEMES:
            s = one(args.res, scheme, args.t_end)
            paper_wall = paper_wall or s["wall_s"]
            rows.append(
                f"| {rnd} | {scheme} | {s['particles']} | {s['steps']} | "
                f"{s['wall_s']:.1f} | {s['particle_steps_per_s']:.3g} | "
                f"{s['rebuilds']} | {s['reallocations']} | "
                f"{s['neighbour_capacity']} | {s['wall_s'] / paper_wall:.2f} |"
            )
            print(rows[-1], flush=True)
    made = store.built_with()
    text = "\n".join(
        [
            f"Lobovsky member cost at H/l0 = {args.res}, to t = {args.t_end} s, "
            "float64, paper and stabilised in turns in one process "
            f"(`member_cost.py`; jax {made['jax']}, commit {made['commit']}; "
            "compile included).",
            "",
            *rows,
            "",
        ]
    )
    out = HERE / "results" / f"member_cost_{args.res}.md"
    out.write_text(text)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
