"""The 3D bridge washout drawn as the paper drew it: shaded marching-cubes
surfaces of the water, with the floor, end walls and piers grey and the
superstructure red (``emps render``, ``--style surface``, the default in 3D).

    python experiments/pictures/bridge_3d.py [RUN.h5]

Without RUN.h5 it first runs ``emps run bridge_3d`` (88 613 particles,
0.8 s; about 40 minutes on 2 cores) into ``experiments/pictures/runs/``
(ignored by git). It renders the frames nearest t = 0.2, 0.4, 0.6 and 0.8 s
and writes ``experiments/pictures/results/bridge_3d_surface.png`` (the four
side by side, two by two) and ``bridge_3d_surface.json`` (the frames drawn,
the run's dropped-particle count and bearing outcome).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageOps

from emps_jax import cli, io, render

HERE = Path(__file__).parent
RESULTS = HERE / "results"
TIMES = (0.2, 0.4, 0.6, 0.8)  # s


def main() -> None:
    if len(sys.argv) > 1:
        run_path = Path(sys.argv[1])
    else:
        out = HERE / "runs" / "bridge_3d"
        assert cli.main(["run", "bridge_3d", "--out", str(out), "--quiet"]) == 0
        run_path = out / "run.h5"
    with io.Run.open(run_path) as run:
        frames = sorted({int(np.argmin(np.abs(run.times - t))) for t in TIMES})
        times = [float(run.times[k]) for k in frames]
        dropped = int(run.frame(-1).dropped)
        failed = run.bodies["failed_time"].tolist() if run.bodies else []
        end = float(run.times[-1])
    got = render.render_run(
        run_path,
        HERE / "runs" / "bridge_3d_render",
        frames,
        animation=False,
        width_px=900,
    )
    tiles = [Image.open(p).convert("RGB") for p in got["snapshots"]]
    # one crop for all four: the box around everything that is not white
    boxes = [ImageOps.invert(t).getbbox() for t in tiles]
    crop = tuple(f(b[i] for b in boxes) for i, f in enumerate((min, min, max, max)))
    tiles = [ImageOps.expand(t.crop(crop), border=12, fill="white") for t in tiles]
    w, h = tiles[0].size
    cols = 2
    rows = -(-len(tiles) // cols)
    sheet = Image.new("RGB", (cols * w, rows * h), "white")
    for i, tile in enumerate(tiles):
        sheet.paste(tile, ((i % cols) * w, (i // cols) * h))
    if sheet.width > 1200:
        scale = 1200 / sheet.width
        size = (1200, round(sheet.height * scale))
        sheet = sheet.resize(size, Image.LANCZOS)
    RESULTS.mkdir(exist_ok=True)
    sheet = sheet.convert("P", palette=Image.Palette.ADAPTIVE, colors=128)
    sheet.save(RESULTS / "bridge_3d_surface.png", optimize=True)  # small to commit
    summary = {
        "run": str(run_path),
        "frames": frames,
        "t": times,
        "t_end": end,
        "dropped_fluid_particles": dropped,
        "bearings_failed_time_s": failed,
    }
    (RESULTS / "bridge_3d_surface.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
