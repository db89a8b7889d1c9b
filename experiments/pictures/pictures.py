"""The docs pictures of the dam break and of the dam break with a body, drawn by
``emps_jax.render`` from runs of the built-in cases.

    python experiments/pictures/pictures.py [--quick] [--only dam_break_body]

Runs ``emps run dam_break_2d`` (0.4 s, a/l0 = 20, about half a minute on 2
cores) and ``emps run dam_break_body_2d`` (1.2 s, about two minutes), and
writes into ``experiments/pictures/results/``:

* ``dam_break.png``, ``dam_break_body.png``: frames stacked top to bottom,
  fluid coloured by pressure (dam break) or speed (with the body), walls
  grey, the body red, the free surface (``emps_jax.surface``, level 1/2)
  magenta;
* ``dam_break_body_forces.png``: the fluid force and torque on the body;
* ``results.json``: per drawn frame, the area inside the free surface (the
  fluid mirrored at the tank walls, as drawn, and without the mirror) against
  N l0^2, and each run's wall time.

The run files (with their XDMF files for ParaView) stay in
``experiments/pictures/runs/`` (ignored by git). ``--quick`` runs at
a/l0 = 10 to try the script out; the committed pictures are from the default.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from PIL import Image

from emps_jax import cli, io, render, surface
from emps_jax.state import Tag

HERE = Path(__file__).parent
RESULTS = HERE / "results"
RUNS = HERE / "runs"

# picture -> (case, overrides, times to draw in s, what colours the fluid)
PICTURES = {
    "dam_break": (
        "dam_break_2d",
        ["time.t_end=0.4"],
        (0.0, 0.1, 0.2, 0.3, 0.4),
        "pressure",
    ),
    "dam_break_body": ("dam_break_body_2d", [], (0.0, 0.3, 0.6, 0.9, 1.2), "speed"),
}


def run(case: str, sets: list[str], out: Path) -> tuple[Path, float]:
    args = ["run", case, "--out", str(out), "--quiet", "--set", "output.plot=false"]
    for s in sets:
        args += ["--set", s]
    t0 = time.perf_counter()
    code = cli.main(args)
    if code != 0:
        raise SystemExit(f"emps run {case} failed with exit code {code}")
    return out / "run.h5", time.perf_counter() - t0


def picture(run_path: Path, times, name: str, color: str, width_px: int = 760) -> dict:
    """Stack the frames nearest to ``times`` into results/<name>.png."""
    with io.Run.open(run_path) as run:
        view = render.RunView(run, run_path)
        frames = [int(np.argmin(np.abs(view.t - t))) for t in times]
        painter = render.Painter(
            view,
            view.extent(frames),
            color,
            view.value_limit(frames, color),
            width_px=width_px,
        )
        panels, areas = [], []
        for k in frames:
            painter.draw(k)
            panels.append(painter.rgb())
            x = run.frame(k).x_of(Tag.FLUID)
            target = len(x) * view.l0**2
            drawn = surface.reconstruct(x, view.l0, walls=view.tank_walls).measure()
            free = surface.reconstruct(x, view.l0).measure()
            areas.append(
                dict(
                    frame=k,
                    t=float(view.t[k]),
                    particle_area_m2=target,
                    area_m2=drawn,
                    relative_error=drawn / target - 1,
                    relative_error_walls_as_free_surface=free / target - 1,
                )
            )
        painter.close()
        forces = None
        if view.has_bodies:
            forces = render.force_history(view, RESULTS / f"{name}_forces.png")
    img = Image.fromarray(np.concatenate(panels, axis=0))
    path = RESULTS / f"{name}.png"
    img.convert("P", palette=Image.Palette.ADAPTIVE, colors=128).save(
        path, optimize=True
    )
    out = dict(picture=str(path.relative_to(HERE)), frames=areas)
    if forces is not None:
        out["forces"] = str(forces.relative_to(HERE))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="a/l0 = 10, to try it out")
    ap.add_argument("--only", choices=sorted(PICTURES), action="append")
    args = ap.parse_args()
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / "results.json"
    results = json.loads(path.read_text()) if path.exists() else {}
    for name in args.only or PICTURES:
        case, sets, times, color = PICTURES[name]
        sets = [*sets, "numerics.l0=0.0057"] if args.quick else sets
        run_path, wall = run(case, sets, RUNS / name)
        entry = picture(run_path, times, name, color)
        entry.update(case=case, overrides=sets, color=color, run_wall_s=round(wall, 1))
        results[name] = entry
        for a in entry["frames"]:
            print(
                f"{name}: t = {a['t']:.2f} s, area inside the free surface against "
                f"N l0^2: {100 * a['relative_error']:+.2f} % (walls mirrored), "
                f"{100 * a['relative_error_walls_as_free_surface']:+.2f} % (not)"
            )
    path.write_text(json.dumps(results, indent=1) + "\n")
    print(f"pictures: {', '.join(sorted(p.name for p in RESULTS.glob('*.png')))}")


if __name__ == "__main__":
    main()
