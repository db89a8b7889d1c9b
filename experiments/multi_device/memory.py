"""Memory per particle of the one-device chunk, 2D and 3D, float32 and
float64, from XLA's memory analysis of the compiled chunk (arguments,
outputs and temporaries, less what is aliased), and from it the largest
run that fits one 80 GB GPU (90 % of it usable).

The dam breaks of ``experiments/bench/bench.py`` (2D 90 k, 3D 100 k), each
compiled, not run, one chunk of 2 frames of 50 steps. The 3D figure at
production size is ``big_3d.py``'s.

    python experiments/multi_device/memory.py     # results/memory.json, memory.md
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).parent
OUT = HERE / "results"
A = 0.05715
CASES = {  # name: (case, a/l0, tank, fluid block)
    "2d_90k": ("dam_break_2d", 200, "[0.4, 0.1715]", None),
    "3d_100k": (
        "dam_break_3d",
        23,
        "[0.2286, 0.05715, 0.1715]",
        "scene.fluid=[{min=[0,0,0],max=[0.05715,0.05715,0.1143]}]",
    ),
}
GPU_BYTES = 80e9 * 0.9


def one(name: str, dtype: str) -> dict:
    import big_3d

    from emps_jax import config
    from emps_jax.rollout import Simulation

    case, res, tank, block = CASES[name]
    sets = [
        f"numerics.l0={A / res}",
        f"numerics.dtype={dtype}",
        f"scene.tank={tank}",
        "time.frames_per_chunk=2",
        "output.plot=false",
    ] + ([block] if block else [])
    probe = Simulation.from_config(config.load(case, sets))
    sim = Simulation.from_config(
        config.load(case, sets + [f"time.save_dt={50 * probe.dt}"])
    )
    sim.nbr = sim.allocate(sim.state, 0)
    row = {"name": name, "dtype": dtype, "particles": sim.n_particles}
    row |= big_3d.memory_per_particle(sim)
    row["neighbour_capacity"] = int(sim.nbr.idx.shape[1])
    return row


def main() -> None:
    if len(sys.argv) == 3:  # one case, in its own process
        print(json.dumps(one(sys.argv[1], sys.argv[2])))
        return
    rows = []
    for name in CASES:
        for dtype in ("float32", "float64"):
            out = subprocess.run(
                [sys.executable, __file__, name, dtype], capture_output=True, text=True
            )
            if out.returncode:
                print(out.stderr[-2000:], file=sys.stderr)
                continue
            rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(rows[-1], flush=True)
    big = OUT / "big_3d.json"
    for r in (json.loads(big.read_text()) if big.exists() else {}).values():
        if "bytes_per_particle" in r:
            rows.append(
                {
                    "name": f"3d_{r['particles'] // 1000}k "
                    f"({r.get('case', 'spheric')}, big_3d.py)",
                    "dtype": r["dtype"],
                    "particles": r["particles"],
                    "bytes_per_particle": r["bytes_per_particle"],
                    "neighbour_capacity": r["neighbour_capacity"],
                }
            )
    for r in rows:
        r["largest_on_80GB"] = int(GPU_BYTES / r["bytes_per_particle"])
    OUT.mkdir(exist_ok=True)
    (OUT / "memory.json").write_text(json.dumps(rows, indent=1))
    lines = [
        "| case | dtype | particles | list width | bytes per particle | largest run on one 80 GB GPU (90 % usable) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['name']} | {r['dtype']} | {r['particles']} | {r['neighbour_capacity']} "
            f"| {r['bytes_per_particle']:.0f} | {r['largest_on_80GB'] / 1e6:.1f} M |"
        )
    (OUT / "memory.md").write_text("\n".join(lines) + "\n")
    print((OUT / "memory.md").read_text())


if __name__ == "__main__":
    main()
