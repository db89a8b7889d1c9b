"""The stabilised step's and the corrected gradient's cost beside the paper
scheme's: one E-MPS step of each, in turns in one process (this machine
drifts by 30 % within an hour).

The dam breaks of ``profile.py`` at rest, float32; each scheme's step in a
``lax.scan`` of 10 with the in-step list check, best of 3 per round.

    python experiments/bench/schemes.py [--cases 2d_90k] [--rounds 4]
    python experiments/bench/schemes.py --table   # only rewrite schemes.md

Writes schemes.json and schemes.md beside this file. Particle-steps count
every particle the step holds (fluid, wall, dummy); fluid particle-steps,
beside them, the fluid only.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import jax
import numpy as np
from jax import lax

sys.path.insert(0, str(Path(__file__).parent))
from profile import CASES, A, timed_rounds  # noqa: E402  (this folder's profile.py)

from emps_jax import bridge, config, fluid  # noqa: E402
from emps_jax.rollout import Simulation  # noqa: E402

HERE = Path(__file__).parent
# each row's settings beside the paper scheme's
SCHEMES = {
    "paper": [],
    "stabilised": ["numerics.scheme=stabilised"],
    "paper, corrected gradient": ["numerics.gradient=corrected"],
    # where the stabilised step's extra cost goes: each remedy left out
    "stabilised, no shifting": ["numerics.scheme=stabilised", "numerics.shifting=0"],
    "stabilised, no diffusion": [
        "numerics.scheme=stabilised",
        "numerics.density_diffusion=0",
    ],
}


def case_config(case_name: str, scheme: str = "paper", rows: dict = SCHEMES):
    """The Config of one case of ``profile.CASES`` (float32) with one row of
    ``rows`` (its overrides; SCHEMES by default)."""
    case, res, tank, extra = CASES[case_name]
    sets = [f"numerics.l0={A / res}", "numerics.dtype=float32", f"scene.tank={tank}"]
    sets += [extra] if extra else []
    return config.load(case, sets + rows[scheme])


def fluid_count(case_name: str) -> int:
    """The case's fluid particles, from its scene alone (nothing compiled)."""
    return bridge.scene_of(case_config(case_name))[1].counts["fluid"]


def scan_of(case_name: str, scheme: str, rows: dict = SCHEMES):
    """(jitted scan of 10 steps, args, 10, particles) of one row of ``rows``."""
    sim = Simulation.from_config(case_config(case_name, scheme, rows))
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
    ap.add_argument("--table", action="store_true")
    args = ap.parse_args()
    if args.table:
        done = json.loads((HERE / "schemes.json").read_text())
        rows = done["rows"] if isinstance(done, dict) else done
        meta = done_rounds(done)
        write(rows, meta)
        (HERE / "schemes.json").write_text(
            json.dumps({"meta": meta, "rows": rows}, indent=1)
        )
        return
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
                    "fluid": fluid_count(case),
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
    meta = {
        "rounds": args.rounds,
        "platform": jax.devices()[0].platform,
        "cores": os.cpu_count(),
        "cpu": cpu_model(),
    }
    (HERE / "schemes.json").write_text(
        json.dumps({"meta": meta, "rows": rows}, indent=1)
    )
    print(write(rows, meta))


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), "unknown" where none is given:
    the ratios depend on it (1.25x on one 2-core machine, 1.45-1.50x on
    another, in CHANGELOG.md)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def done_rounds(done) -> dict:
    """The run's meta; a bare list (before the meta was stored) was 6 rounds
    on 2 CPU cores, as its table said."""
    if isinstance(done, dict):
        return done["meta"]
    return {"rounds": 6, "platform": "cpu", "cores": 2}


def write(rows: list[dict], meta: dict) -> str:
    """schemes.md from the rows; a row without its fluid count gets it from
    the case's scene."""
    for r in rows:
        r.setdefault("fluid", fluid_count(r["case"]))
    lines = [
        f"One step at rest, float32, in turns in one process, {meta['rounds']} rounds "
        f"(best of 3 each), {meta['platform']}, {meta['cores']} cores, "
        f"{meta.get('cpu', 'CPU not recorded')}:",
        "",
        "| case | scheme | particles | fluid | best ms | median ms | x paper (best) "
        "| x paper (median of rounds) | M particle-steps/s | M fluid particle-steps/s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['case']} | {r['scheme']} | {r['particles']} | {r['fluid']} | "
        f"{r['best_ms']} | {r['median_ms']} | {r['ratio_best']} | "
        f"{r['ratio_round_median']} | {r['M_particle_steps_per_s']} | "
        f"{r['fluid'] / r['best_ms'] / 1e3:.2f} |"
        for r in rows
    ]
    text = "\n".join(lines) + "\n"
    (HERE / "schemes.md").write_text(text)
    return text


if __name__ == "__main__":
    main()
