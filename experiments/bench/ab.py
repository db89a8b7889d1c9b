"""One E-MPS step of an earlier commit against the working tree, in turns in
one process, so that this machine's drift (30 % within an hour) falls on
both alike.

The earlier commit's ``emps_jax`` is unpacked (``git archive``) under
another name and imported beside the working tree's. Both step the same
scene, built by the working tree (the dam breaks of ``profile.py`` at rest,
float32): one step with the in-step list check inside a ``lax.scan`` of 10,
and one forced neighbour rebuild. The table gives the best round and the
median (best of 3 per round). ``--mid T``: from the state of a run to t = T s
(stepped first by the working tree) instead of rest, where the flow has
disordered the particles (the list is allocated at that state, so the scan
of 10 rebuilds only if a particle moves half the skin within it).

    python experiments/bench/ab.py b21ddb9 --out experiments/bench/ab.json
    python experiments/bench/ab.py 355022a --cases 2d_90k --mid 0.09 --out experiments/bench/ab_mid.json
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import jax
import numpy as np
from jax import lax

from emps_jax import config
from emps_jax.rollout import Simulation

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


def same_fields(obj, cls):
    """An instance of ``cls`` (a dataclass) with ``obj``'s values of its fields."""
    return cls(**{f.name: getattr(obj, f.name) for f in dataclasses.fields(cls)})


def variants(name: str, sim: Simulation, tag: np.ndarray) -> dict:
    """(step, rebuild) functions of package ``name`` for the scene of ``sim``."""
    fluid = importlib.import_module(f"{name}.fluid")
    neighbours = importlib.import_module(f"{name}.neighbours")
    params = same_fields(sim.params, fluid.FluidParams)
    nb = same_fields(sim.neighbours, neighbours.Neighbours)
    nbr = nb.allocate(sim.state.particles.x)
    step = fluid.make_step(params, nb, tag, update_list=True)

    def scan(s, n):
        return lax.scan(lambda c, _: (step(*c), None), (s, n), None, length=10)[0]

    return {
        "step": (jax.jit(scan), (sim.state, nbr), 10),
        "rebuild": (jax.jit(nb.rebuild), (sim.state.particles.x, nbr), 1),
    }


def compare(case_name: str, names: list[str], rounds: int, mid: float) -> list[dict]:
    case, res, tank, block_set = CASES[case_name]
    sets = [f"numerics.l0={A / res}", "numerics.dtype=float32", f"scene.tank={tank}"]
    if mid > 0:  # frames every ~5 ms up to t = mid
        sets += [
            f"time.t_end={mid}",
            f"time.save_dt={mid / max(1, round(mid / 0.005))}",
        ]
    sim = Simulation.from_config(
        config.load(case, sets + ([block_set] if block_set else []))
    )
    if mid > 0:
        sim.run(progress=False)
    tag = np.asarray(sim.state.particles.tag)
    fns = {(n, k): v for n in names for k, v in variants(n, sim, tag).items()}
    ms = timed_rounds(fns, rounds)
    rows = []
    for (name, what), v in ms.items():
        rows.append(
            {
                "case": case_name,
                "state": f"t = {mid} s" if mid > 0 else "rest",
                "particles": len(tag),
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
    ap.add_argument("--mid", type=float, default=0.0, help="time from t = MID s")
    ap.add_argument("--out", default=str(Path(__file__).parent / "ab.json"))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        names = [unpack(args.rev, Path(tmp)), "emps_jax"]
        rows = [r for c in args.cases for r in compare(c, names, args.rounds, args.mid)]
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
