"""Reverse-mode cost of a 2000-step design rollout against the forward rollout.

For the smooth peak uplift of a held deck over 2000 steps (0.22 s, from just
before the bore hits, ``common.py``), compiles and times: the forward
rollout; reverse mode (``jax.grad``, with JAX's transposes and with the
pair sums' gathering adjoints, ``design.Setup(adjoint=...)``) with a checkpoint per chunk of C steps
(``remat = "chunk"``) and with a checkpoint per chunk and per step
(``remat = "step"``); forward mode (``jax.jvp``, one direction); and, compiled
only, reverse mode without checkpoints. Memory is XLA's compiled memory
analysis (arguments + outputs + temporaries - aliased, bytes), time the best
of ``--repeat`` calls after compilation.

    python experiments/design/memory.py [--steps 2000] [--chunks 25 40 50] [--repeat 3] \
        [--adjoints autodiff gather]

Writes results/memory.json and prints a table.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import common
import jax

from emps_jax import design as D

HERE = Path(__file__).parent


def memory(compiled) -> dict:
    m = compiled.memory_analysis()
    out = {
        k: int(getattr(m, f"{k}_size_in_bytes"))
        for k in ("argument", "output", "temp", "alias", "generated_code")
    }
    out["peak"] = out["argument"] + out["output"] + out["temp"] - out["alias"]
    return out


def measure(name, fn, args, run=True, repeat=1) -> dict:
    """Compile ``fn`` and time the best of ``repeat`` calls (single calls on
    this shared 2-core machine vary by up to 1.5x)."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    row = {"name": name, "compile_s": time.perf_counter() - t0, **memory(compiled)}
    if run:
        walls = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(*args))
            walls.append(time.perf_counter() - t0)
        row["wall_s"] = min(walls)
        row["walls_s"] = walls
    print(f"  {name}: {row.get('wall_s', float('nan')):.2f} s", flush=True)
    return row


OBJ = D.Objective(temperature=0.05)


def f_of(setup):
    """The smooth peak uplift of ``setup``'s rollout, f(design, params,
    state, nbr)."""
    return lambda d, prm, s, nb: D.objective(d, prm, s, nb, setup, OBJ)[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--chunks", type=int, nargs="+", default=[25, 40, 50])
    ap.add_argument("--repeat", type=int, default=3, help="timed calls, best kept")
    ap.add_argument(
        "--adjoints",
        nargs="+",
        default=["autodiff", "gather"],
        help="design.Setup adjoints to time",
    )
    ap.add_argument(
        "--no-plain", action="store_true", help="skip the uncheckpointed compile"
    )
    args = ap.parse_args()
    case = common.case()
    d0 = case.default
    start = (d0, *case.start)  # design, params, state, neighbour list
    direction = D.unit("clearance")

    rows = []
    base = D.Setup.of(case, args.steps, args.chunks[0], "none")
    rep = args.repeat
    rows.append(measure("forward", f_of(base), start, repeat=rep))
    for adjoint in args.adjoints:
        for c in args.chunks:
            for remat in ("chunk", "step"):
                setup = D.Setup.of(case, args.steps, c, remat, adjoint=adjoint)
                tail = "" if adjoint == "autodiff" else f", adjoint={adjoint}"
                rows.append(
                    measure(
                        f"reverse, remat={remat}, C={c}{tail}",
                        jax.grad(f_of(setup)),
                        start,
                        repeat=rep,
                    )
                )
    f = f_of(base)
    rows.append(
        measure(
            "forward mode (jvp, 1 direction)",
            lambda d, prm, s, nb: jax.jvp(
                lambda x: f(x, prm, s, nb), (d,), (direction,)
            ),
            start,
            repeat=rep,
        )
    )
    if not args.no_plain:
        rows.append(
            measure(
                "reverse, no checkpoints (compiled only)",
                jax.grad(f_of(base)),
                start,
                run=False,
            )
        )
    fwd = rows[0]
    for r in rows:
        r["memory_ratio"] = r["peak"] / fwd["peak"]
        r["temp_ratio"] = r["temp"] / max(fwd["temp"], 1)
        if "wall_s" in r:
            r["time_ratio"] = r["wall_s"] / fwd["wall_s"]
    print(
        f"{args.steps} steps, {case.state.particles.x.shape[0]} particles, "
        f"neighbour capacity {case.nbr.idx.shape[1]}, {jax.devices()[0].platform}"
    )
    print(
        f"{'run':44s} {'peak MB':>9s} {'x fwd':>6s} {'temp MB':>9s} {'wall s':>8s} {'x fwd':>6s}"
    )
    for r in rows:
        wall = (
            f"{r['wall_s']:8.2f} {r['time_ratio']:6.2f}"
            if "wall_s" in r
            else f"{'-':>8s} {'-':>6s}"
        )
        print(
            f"{r['name']:44s} {r['peak'] / 2**20:9.1f} {r['memory_ratio']:6.2f} "
            f"{r['temp'] / 2**20:9.1f} {wall}"
        )
    out = {
        "steps": args.steps,
        "particles": int(case.state.particles.x.shape[0]),
        "neighbour_capacity": int(case.nbr.idx.shape[1]),
        "platform": jax.devices()[0].platform,
        "cpu_cores": __import__("os").cpu_count(),
        "objective": "smooth_peak_uplift, temperature 0.05 W, raw F",
        "rows": rows,
        "targets": {"memory_ratio": 4.0, "time_ratio": 5.0},
    }
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "memory.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
