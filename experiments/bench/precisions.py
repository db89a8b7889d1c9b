"""What a float32 run's float64 positions (``numerics.positions``) cost:
one paper-scheme step in float32, in float32 with float64 positions and in
float64, in turns in one process (this machine drifts by 30 % within an
hour).

The 2D 90 k dam break of ``profile.py`` at rest; each step in a
``lax.scan`` of 10 with the in-step list check, best of 3 per round.

    python experiments/bench/precisions.py [--rounds 6]

Writes precisions.json and precisions.md beside this file.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from profile import timed_rounds  # noqa: E402  (this folder's profile.py)

from schemes import cpu_model, scan_of  # noqa: E402

HERE = Path(__file__).parent
CASE = "2d_90k"
ROWS = {
    "float32": [],
    "float32, float64 positions": ["numerics.positions=float64"],
    "float64": ["numerics.dtype=float64"],
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=6)
    args = ap.parse_args()
    # every row in one process: float64 arrays need x64 from the start
    jax.config.update("jax_enable_x64", True)
    built = {r: scan_of(CASE, r, ROWS) for r in ROWS}
    ms = timed_rounds({r: v[:3] for r, v in built.items()}, args.rounds)
    base = ms["float32"]
    rows = [
        {
            "case": CASE,
            "precision": r,
            "particles": built[r][3],
            "best_ms": round(min(ms[r]), 2),
            "median_ms": round(float(np.median(ms[r])), 2),
            "ratio_best": round(min(ms[r]) / min(base), 3),
            "ratio_round_median": round(float(np.median(np.divide(ms[r], base))), 3),
        }
        for r in ROWS
    ]
    meta = {"rounds": args.rounds, "cores": os.cpu_count(), "cpu": cpu_model()}
    (HERE / "precisions.json").write_text(
        json.dumps({"meta": meta, "rows": rows}, indent=1)
    )
    lines = [
        f"One paper-scheme step at rest, {CASE}, in turns in one process, "
        f"{meta['rounds']} rounds (best of 3 each), {jax.devices()[0].platform}, "
        f"{meta['cores']} cores, {meta['cpu']} (`python experiments/bench/precisions.py`):",
        "",
        "| precision | particles | best ms | median ms | x float32 (best) "
        "| x float32 (median of rounds) |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['precision']} | {r['particles']} | {r['best_ms']} | {r['median_ms']} "
        f"| {r['ratio_best']} | {r['ratio_round_median']} |"
        for r in rows
    ]
    text = "\n".join(lines) + "\n"
    (HERE / "precisions.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
