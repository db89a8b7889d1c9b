"""The device check in one command: the production-size 3D window
(``big_3d.py``) on the first device and the slab-equality checks of
``tests/_sharded_checks.py`` on up to four devices (on the host's CPU with
forced devices where fewer than two are present), as one JSON.

    bash experiments/multi_device/gpu.sh [OUT_DIR]    # installs only what is missing

or, with JAX for the accelerator already installed,

    python experiments/multi_device/gpu.py OUT_DIR [--l0 0.0075] [--steps 20] \
        [--cases spheric bridge] [--bridge-l0 0.0065]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).parent
ROOT = HERE.parent.parent
CHECKS = ROOT / "tests" / "_sharded_checks.py"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--l0", type=float, default=0.0075)
    ap.add_argument("--steps", type=int, default=20)
    # big_3d.py's cases; "bridge" (the five spans, 2.1 M at 6.5 mm) adds two
    # more compilations of a 2 M particle chunk
    ap.add_argument("--cases", nargs="+", default=["spheric"])
    ap.add_argument("--bridge-l0", type=float, default=0.0065)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    import jax

    result = {
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "jax": jax.__version__,
    }
    for case in args.cases:
        l0 = args.bridge_l0 if case == "bridge" else args.l0
        for dtype in ("float32", "float64"):
            t0 = time.perf_counter()
            out = subprocess.run(
                [sys.executable, str(HERE / "big_3d.py"), "--case", case]
                + ["--l0", str(l0), "--steps", str(args.steps), "--dtype", dtype],
                capture_output=True,
                text=True,
            )
            name = "big_3d" if case == "spheric" else f"big_3d_{case}"
            result[f"{name}_{dtype}"] = (
                json.loads(out.stdout.strip().splitlines()[-1])
                if out.returncode == 0
                else {"failed": out.stderr[-3000:]}
            )
            result[f"{name}_{dtype}_wall_s"] = round(time.perf_counter() - t0, 1)
            (args.out / "gpu.json").write_text(json.dumps(result, indent=1))

    env = dict(os.environ)
    if len(jax.devices()) < 2:  # equality on forced host devices instead
        env["JAX_PLATFORMS"] = "cpu"
    t0 = time.perf_counter()
    path = args.out / "sharded_checks.json"
    out = subprocess.run(
        [sys.executable, str(CHECKS), str(path)],
        env=env,
        capture_output=True,
        text=True,
    )
    result["sharded_checks"] = (
        json.loads(path.read_text())
        if out.returncode == 0
        else {"failed": out.stderr[-3000:]}
    )
    result["sharded_checks_on"] = "gpu" if len(jax.devices()) >= 2 else "forced cpu"
    result["sharded_checks_wall_s"] = round(time.perf_counter() - t0, 1)
    (args.out / "gpu.json").write_text(json.dumps(result, indent=1))
    print(json.dumps(result)[:4000])


if __name__ == "__main__":
    main()
