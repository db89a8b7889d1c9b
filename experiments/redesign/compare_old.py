"""The one-engine redesign against the code before it: the same states over
the first steps of a dam break, a floating box and the bridge section.

The earlier commit's ``emps_jax`` is unpacked (``git archive``) under another
name and imported beside the working tree's. Each case is built by each
package through its own public API and stepped one jitted step at a time
(``rollout.run_steps`` before, ``Simulation.run_steps`` now), float64; the
table gives the largest relative difference of positions, velocities and
pressures after ``--steps`` steps (positions relative to the domain's size,
velocities to sqrt(g H), pressures to rho0 g H).

    python experiments/redesign/compare_old.py 532d908 --out experiments/redesign/compare_old.json
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

from emps_jax import config  # noqa: E402
from emps_jax.rollout import Simulation  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "experiments" / "bench"))
from ab import unpack  # noqa: E402  (the earlier commit's package, importable)

CASES = {
    "dam_break_2d": ["numerics.l0=0.0057"],
    "floating_box_2d": [],
    "bridge_section_2d": ["numerics.l0=0.008"],
}


def old_states(name: str, case: str, sets: list[str], n_steps: int):
    cfg_mod = importlib.import_module(f"{name}.config")
    rollout = importlib.import_module(f"{name}.rollout")
    sim = rollout.Simulation.from_config(cfg_mod.load(case, sets))
    s = rollout.run_steps(sim, n_steps)
    return s.particles, s.bodies.x, sim.params.dt


def new_states(case: str, sets: list[str], n_steps: int):
    sim = Simulation.from_config(config.load(case, sets))
    s = sim.run_steps(n_steps)
    return s.particles, s.bodies.x, sim.dt, sim


def compare(name: str, case: str, sets: list[str], n_steps: int) -> dict:
    sets = [*sets, "numerics.dtype=float64", "time.settle=0"]
    po, bo, dt_old = old_states(name, case, sets, n_steps)
    pn, bn, dt_new, sim = new_states(case, sets, n_steps)
    cfg = sim.cfg
    height = sim.particles.fluid_height
    size = float(np.max(sim.particles.domain_hi - sim.particles.domain_lo))
    speed = math.sqrt(cfg.physics.g * height)
    p_scale = cfg.physics.rho0 * cfg.physics.g * height

    def diff(a, b, scale):
        return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / scale)

    row = {
        "case": case,
        "particles": int(pn.x.shape[0]),
        "steps": n_steps,
        "dt_equal": dt_old == dt_new,
        "x": diff(po.x, pn.x, size),
        "v": diff(po.v, pn.v, speed),
        "p": diff(po.p, pn.p, p_scale),
        "moved_l0": float(np.max(np.abs(np.asarray(pn.x) - sim.particles.x)))
        / cfg.numerics.l0,
    }
    if bn.shape[0]:
        row["body_x"] = diff(bo, bn, size)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", nargs="?", default="532d908")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        name = unpack(args.rev, Path(tmp))
        sha = subprocess.run(
            ["git", "rev-parse", args.rev],
            cwd=ROOT,
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
        rows = [compare(name, c, s, args.steps) for c, s in CASES.items()]
    lines = [
        f"Old code {sha[:7]} against the working tree, float64, {args.steps} steps",
        "",
        "| case | particles | moved (l0) | x | v | p | body x |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['case']} | {r['particles']} | {r['moved_l0']:.3f} | {r['x']:.2e} "
            f"| {r['v']:.2e} | {r['p']:.2e} | {r.get('body_x', float('nan')):.2e} |"
        )
    print("\n".join(lines))
    if args.out:
        args.out.write_text(json.dumps({"rev": sha, "rows": rows}, indent=1) + "\n")
        args.out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    worst = max(max(r["x"], r.get("body_x", 0.0)) for r in rows)
    return 0 if worst <= 1e-12 else 1


if __name__ == "__main__":
    raise SystemExit(main())
