"""The reverse-mode ratios of ``memory.py`` again, with the runs called in
turns: this machine's speed drifts by tens of per cent within an hour, and
``memory.py`` times each run's calls one after another.

The forward rollout, reverse mode with JAX's transposes (``remat="step"``,
25-step chunks) and reverse mode with the pair sums' gathering adjoints
(``adjoint="gather"``, ``remat="chunk"``, 25-step chunks), 2000 steps of the
design variant (``common.py``), compiled once each, then called in turns for
``--rounds`` rounds.

    python experiments/design/memory_turns.py [--rounds 4]

Writes results/memory_turns.json: each run's wall times per round, s.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import common
import jax
from memory import f_of  # this folder's memory.py

from emps_jax import design as D

HERE = Path(__file__).parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args()
    case = common.case()
    start = (case.default, *case.start)

    n = args.steps
    runs = {
        "forward": f_of(D.Setup.of(case, n, 25, "none")),
        "reverse, remat=step, C=25, autodiff": jax.grad(
            f_of(D.Setup.of(case, n, 25, "step"))
        ),
        "reverse, remat=chunk, C=25, gather": jax.grad(
            f_of(D.Setup.of(case, n, 25, "chunk", adjoint="gather"))
        ),
    }
    compiled = {k: jax.jit(f).lower(*start).compile() for k, f in runs.items()}
    walls = {k: [] for k in compiled}
    for r in range(args.rounds):
        for k, c in compiled.items():
            t0 = time.perf_counter()
            jax.block_until_ready(c(*start))
            walls[k].append(time.perf_counter() - t0)
        print(r, {k: round(v[-1], 2) for k, v in walls.items()}, flush=True)
    best = {k: min(v) for k, v in walls.items()}
    print({k: f"{v:.2f} s, {v / best['forward']:.2f}x" for k, v in best.items()})
    (HERE / "results" / "memory_turns.json").write_text(
        json.dumps({"steps": n, "walls_s": walls}, indent=1)
    )


if __name__ == "__main__":
    main()
