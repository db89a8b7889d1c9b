"""One E-MPS step of an earlier commit against the working tree, in turns in
one process, so that this machine's drift (30 % within an hour) falls on
both alike.

The earlier commit's ``emps_jax`` is unpacked (``git archive``) under
another name and imported beside the working tree's. Each package builds
the same scene through its own public API (the dam breaks of ``profile.py``
at rest, float32) and times one step with the in-step list check inside a
``lax.scan`` of 10, and one forced neighbour rebuild. The table gives the
best round and the median (best of 3 per round).

    python experiments/bench/ab.py 532d908 --out experiments/bench/ab.json
"""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import jax
import numpy as np
from jax import lax

sys.path.insert(0, str(Path(__file__).parent))
from profile import CASES, A, timed_rounds  # noqa: E402  (this folder's profile.py)

ROOT = Path(__file__).resolve().parents[2]


def unpack(rev: str, into: Path) -> str:
    """The package of commit ``rev`` as the importable name it returns."""
    sha = subprocess.run(
        ["git", "rev-parse", "--short", rev],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    name = f"emps_{sha}"
    tar = subprocess.run(
        ["git", "archive", sha, "emps_jax"], cwd=ROOT, check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=tar, check=True)
    (into / "emps_jax").rename(into / name)
    sys.path.insert(0, str(into))
    return name


def old_api(name: str) -> bool:
    """True for a package from before the redesign (FluidParams closed over
    by make_step; steps are step(state, nbr))."""
    return hasattr(importlib.import_module(f"{name}.fluid"), "FluidParams")


def variants(name: str, case: str, sets: list[str]) -> dict:
    """(function, args, steps) of one step in a ``lax.scan`` of 10 and of one
    forced rebuild, for package ``name``'s own build of the scene."""
    cfg = importlib.import_module(f"{name}.config").load(case, sets)
    rollout = importlib.import_module(f"{name}.rollout")
    fluid = importlib.import_module(f"{name}.fluid")
    sim = rollout.Simulation.from_config(cfg)
    nb = sim.neighbours
    nbr = nb.allocate(sim.state.particles.x)
    if old_api(name):
        step = fluid.make_step(sim.params, nb, np.asarray(sim.particles.tag))

        def scan(s, n):
            return lax.scan(lambda c, _: (step(*c), None), (s, n), None, length=10)[0]

        args = (sim.state, nbr)
    else:
        step = fluid.make_step(sim.static, nb)

        def scan(p, s, n):
            body = lambda c, _: (step(p, *c), None)  # noqa: E731
            return lax.scan(body, (s, n), None, length=10)[0]

        args = (sim.params, sim.state, nbr)
    return {
        "step": (jax.jit(scan), args, 10),
        "rebuild": (jax.jit(nb.rebuild), (sim.state.particles.x, nbr), 1),
    }


def compare(case_name: str, names: list[str], rounds: int) -> list[dict]:
    case, res, tank, extra = CASES[case_name]
    sets = [f"numerics.l0={A / res}", "numerics.dtype=float32", f"scene.tank={tank}"]
    sets += [extra] if extra else []
    fns = {(n, k): v for n in names for k, v in variants(n, case, sets).items()}
    n_particles = int(fns[(names[-1], "rebuild")][1][0].shape[0])
    ms = timed_rounds(fns, rounds)
    rows = []
    for (name, what), v in ms.items():
        rows.append(
            {
                "case": case_name,
                "state": "rest",
                "particles": n_particles,
                "code": name,
                "timed": what,
                "best_ms": round(min(v), 2),
                "median_ms": round(float(np.median(v)), 2),
            }
        )
        print(rows[-1], flush=True)
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("rev", help="the earlier commit")
    ap.add_argument("--cases", nargs="+", default=list(CASES))
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--out", default=str(Path(__file__).parent / "ab.json"))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        names = [unpack(args.rev, Path(tmp)), "emps_jax"]
        rows = [r for c in args.cases for r in compare(c, names, args.rounds)]
    out = Path(args.out)
    out.write_text(json.dumps({"rev": names[0][5:], "rows": rows}, indent=1))
    lines = [
        f"Commit {names[0][5:]} against the working tree (emps_jax), one process, "
        f"{args.rounds} rounds:",
        "",
        "| case | state | particles | timed | code | best ms | median ms |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['case']} | {r['state']} | {r['particles']} | {r['timed']} | {r['code']} "
        f"| {r['best_ms']} | {r['median_ms']} |"
        for r in sorted(rows, key=lambda r: (r["case"], r["timed"]))
    ]
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
