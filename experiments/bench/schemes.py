"""The stabilised step's and the corrected gradient's cost beside the paper
scheme's: one E-MPS step of each, in turns in one process (this machine
drifts by 30 % within an hour).

The dam breaks of ``profile.py`` at rest, float32; each scheme's step in a
``lax.scan`` of 10 with the in-step list check, best of 3 per round.

    python experiments/bench/schemes.py [--cases 2d_90k] [--rounds 4]

Writes schemes.json and schemes.md beside this file.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import numpy as np
from jax import lax

sys.path.insert(0, str(Path(__file__).parent))
from profile import CASES, A, timed_rounds  # noqa: E402  (this folder's profile.py)

from emps_jax import config, fluid  # noqa: E402
from emps_jax.rollout import Simulation  # noqa: E402

HERE = Path(__file__).parent
# each row's settings beside the paper scheme's
SCHEMES = {
    "paper": [],
    "stabilised": ["numerics.scheme=stabilised"],
    "paper, corrected gradient": ["numerics.gradient=corrected"],
}


def scan_of(case_name: str, scheme: str):
    """(jitted scan of 10 steps, args, 10, particles) of one row of SCHEMES."""
    case, res, tank, extra = CASES[case_name]
    sets = [f"numerics.l0={A / res}", "numerics.dtype=float32", f"scene.tank={tank}"]
    sets += [extra] if extra else []
    sim = Simulation.from_config(config.load(case, sets + SCHEMES[scheme]))
    nbr = sim.neighbours.allocate(sim.state.particles.x)
    step = fluid.make_step(sim.static, sim.neighbours)

    def scan(p, s, n):
        body = lambda c, _: (step(p, *c), None)  # noqa: E731
        return lax.scan(body, (s, n), None, length=10)[0]

    return jax.jit(scan), (sim.params, sim.state, nbr), 10, sim.n_particles


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", nargs="+", default=["2d_90k"])
    ap.add_argument("--rounds", type=int, default=8)
    args = ap.parse_args()
    rows = []
    for case in args.cases:
        built = {s: scan_of(case, s) for s in SCHEMES}
        ms = timed_rounds({s: v[:3] for s, v in built.items()}, args.rounds)
        paper = min(ms["paper"])
        for s in SCHEMES:
            n = built[s][3]
            rows.append(
                {
                    "case": case,
                    "scheme": s,
                    "particles": n,
                    "best_ms": round(min(ms[s]), 2),
                    "median_ms": round(float(np.median(ms[s])), 2),
                    "ratio_best": round(min(ms[s]) / paper, 3),
                    # the machine's speed jumps between rounds; the ratio
                    # within a round, where both ran back to back, less so
                    "ratio_round_median": round(
                        float(np.median(np.divide(ms[s], ms["paper"]))), 3
                    ),
                    "M_particle_steps_per_s": round(n / min(ms[s]) / 1e3, 2),
                }
            )
            print(rows[-1], flush=True)
    (HERE / "schemes.json").write_text(json.dumps(rows, indent=1))
    lines = [
        f"One step at rest, float32, in turns in one process, {args.rounds} rounds "
        f"(best of 3 each), {jax.devices()[0].platform}, {__import__('os').cpu_count()} cores:",
        "",
        "| case | scheme | particles | best ms | median ms | x paper (best) "
        "| x paper (median of rounds) | M particle-steps/s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['case']} | {r['scheme']} | {r['particles']} | {r['best_ms']} | "
        f"{r['median_ms']} | {r['ratio_best']} | {r['ratio_round_median']} | "
        f"{r['M_particle_steps_per_s']} |"
        for r in rows
    ]
    (HERE / "schemes.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
