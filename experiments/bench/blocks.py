"""How many neighbour-list columns a pass should visit at once
(``numerics.pair_block``, ``kernels.field_sum``), by scene size.

For the dam break at rest (float32) at about 2 000, 24 000 and 90 000
particles in 2D and 100 000 in 3D, the wall time of one step (inside a
``lax.scan``, without the in-step list check) with the predictor and
gradient passes visiting 1, 4, 8 or 16 columns per iteration or the whole
list in one fused pass; and, for the
design studies' bridge section (2 386 particles, float64), the forward and
reverse-mode (``remat="step"``) time of a 400-step design rollout with one
column and with one fused pass. Best of 5 (3 for the rollouts).

    python experiments/bench/blocks.py   # writes blocks.json and blocks.md
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import jax
import numpy as np
from jax import lax

from emps_jax import config, fluid, kernels
from emps_jax.rollout import Simulation

sys.path.insert(0, str(Path(__file__).parent))
from profile import best_ms  # noqa: E402  (this folder's profile.py)

HERE = Path(__file__).parent
A = 0.05715
TANK_2D = "[0.4, 0.1715]"
SIZES = {  # case, a / l0, tank, fluid block (as profile.py)
    "2d_2k": ("dam_break_2d", 20, TANK_2D, None),
    "2d_24k": ("dam_break_2d", 100, TANK_2D, None),
    "2d_90k": ("dam_break_2d", 200, TANK_2D, None),
    "3d_100k": (
        "dam_break_3d",
        23,
        "[0.2286, 0.05715, 0.1715]",
        "scene.fluid=[{min=[0,0,0],max=[0.05715,0.05715,0.1143]}]",
    ),
}
BLOCKS = (1, 4, 8, 16, kernels.FUSED)


def best_s(fn, *args, reps: int = 5) -> float:
    return best_ms(fn, *args, reps=reps) / 1e3


def label(block: int) -> str:
    return "fused" if block >= kernels.FUSED else str(block)


def step_times(name: str, case: str, res: int, tank: str, block_set) -> dict:
    sets = [f"numerics.l0={A / res}", "numerics.dtype=float32", f"scene.tank={tank}"]
    cfg = config.load(case, sets + ([block_set] if block_set else []))
    sim = Simulation.from_config(cfg)
    st, nb = sim.state, sim.neighbours
    nbr = nb.allocate(st.particles.x)
    tag = np.asarray(st.particles.tag)
    row = {"case": name, "particles": len(tag), "list_width": int(nbr.idx.shape[1])}
    for block in BLOCKS:
        step = fluid.make_step(sim.params, nb, tag, update_list=False, block=block)

        def scan(s, n, step=step):
            return lax.scan(lambda c, _: (step(*c), None), (s, n), None, length=20)[0]

        row[f"step_ms_{label(block)}"] = round(1e3 * best_s(scan, st, nbr) / 20, 3)
        print(
            f"  {name} block {label(block)}: {row[f'step_ms_{label(block)}']} ms",
            flush=True,
        )
    return row


def design_times(steps: int = 400) -> dict:
    jax.config.update("jax_enable_x64", True)
    sys.path.insert(0, str(HERE.parent / "design"))
    import common

    from emps_jax import design as D

    case = common.case()
    obj = D.Objective(temperature=0.05)
    args = (case.default, case.state, case.nbr)
    row = {"case": "design rollout", "particles": int(case.state.particles.x.shape[0])}
    for block in (1, kernels.FUSED):
        params = dataclasses.replace(case.params, pair_block=block)
        for remat, grad in (("none", False), ("step", True)):
            setup = D.Setup(
                case.family,
                params,
                case.neighbours,
                steps,
                25,
                remat,
                np.asarray(case.sim.particles.tag),
            )

            def f(d, s, nb, setup=setup):
                return D.objective(d, s, nb, setup, obj)[0]

            fn = jax.grad(f) if grad else f
            key = f"{'reverse' if grad else 'forward'}_s_{label(block)}"
            row[key] = round(best_s(fn, *args, reps=3), 3)
            print(f"  design block {label(block)} {key}: {row[key]} s", flush=True)
        row[f"ratio_{label(block)}"] = round(
            row[f"reverse_s_{label(block)}"] / row[f"forward_s_{label(block)}"], 2
        )
    return row


def main():
    rows = [step_times(name, *spec) for name, spec in SIZES.items()]
    design = design_times()
    out = {"steps": rows, "design": design, "cpu_cores": __import__("os").cpu_count()}
    (HERE / "blocks.json").write_text(json.dumps(out, indent=1))
    keys = ["case", "particles", "list_width"] + [f"step_ms_{label(b)}" for b in BLOCKS]
    lines = [
        "| case | particles | list width | "
        + " | ".join(f"step ms, block {label(b)}" for b in BLOCKS)
        + " |",
        "|" + "---|" * len(keys),
    ]
    lines += ["| " + " | ".join(str(r[k]) for k in keys) + " |" for r in rows]
    lines += [
        "",
        f"Design rollout ({design['particles']} particles, float64, 400 steps, "
        "reverse = jax.grad with remat=step):",
        "",
        "| block | forward s | reverse s | reverse / forward |",
        "|---|---|---|---|",
    ]
    for b in ("1", "fused"):
        lines.append(
            f"| {b} | {design[f'forward_s_{b}']} | {design[f'reverse_s_{b}']} | "
            f"{design[f'ratio_{b}']} |"
        )
    (HERE / "blocks.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
