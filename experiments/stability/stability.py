"""Stability map of the E-MPS step: acoustic Courant number against Mach number.

The 2D dam break (Martin & Moyce column) runs to t sqrt(g/H) = 3.5, past the
first wall impact (about 2.4, where a too-large time step fails first), for
each Courant number C = c dt / l0 and Mach number Ma (c = u_max / Ma, eq. 10)
at two resolutions. Courant numbers above the a-priori guard (0.5) pass it
through the documented setting numerics.allow_unstable_dt = true; the guard
itself is never changed. Each run is classified, in this order:

* ``error``: the solver stopped it (NaN, a particle left the domain, or a
  particle faster than the runaway speed 4 u_max); its message is kept;
* ``energy growth``: the fluid's kinetic + potential energy rose above 1.02
  times its starting value at some frame (the flow only dissipates);
* ``pressure noise``: the 99th percentile of the fluid pressure over the
  second half of the run exceeds 5 rho g H (the hydrostatic scale);
* ``stable`` otherwise.

    python experiments/stability/stability.py [--quick]

Writes results.json, results.md and stability.png here.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from emps_jax import config  # noqa: E402
from emps_jax.rollout import Simulation, SimulationError  # noqa: E402
from emps_jax.state import Tag  # noqa: E402

HERE = Path(__file__).parent
A = 0.05715  # column width, m; height 2 A
COURANTS = (0.2, 0.4, 0.7, 1.0, 1.5)
MACHS = (0.05, 0.1, 0.2, 0.4)
RESOLUTIONS = (5, 10)  # a / l0


def energy(x, v, tag, g, rho0, l0, dim):
    fl = tag == Tag.FLUID
    m = rho0 * l0**dim
    return float(np.sum(0.5 * m * np.sum(v[fl] ** 2, axis=1) + m * g * x[fl, dim - 1]))


def one(res: int, courant: float, mach: float) -> dict:
    cfg = config.load(
        "dam_break_2d",
        [
            f"numerics.l0={A / res}",
            f"numerics.courant={courant}",
            "numerics.allow_unstable_dt=true",
            f"physics.mach={mach}",
            "scene.tank=[0.4572, 0.1715]",
            "time.t_end=0.38",
            "time.save_dt=0.02",
            "time.frames_per_chunk=19",
        ],
    )
    sim = Simulation.from_config(cfg)
    frames, message = [], None
    t0 = time.perf_counter()
    try:
        sim.run(on_frames=frames.append, progress=False)
    except SimulationError as e:
        message = str(e)
    wall = time.perf_counter() - t0
    tag, g, rho0, l0 = (
        sim.particles.tag,
        cfg.physics.g,
        cfg.physics.rho0,
        cfg.numerics.l0,
    )
    dim = sim.static.dim
    x = np.concatenate([f.x for f in frames])
    v = np.concatenate([f.v for f in frames])
    p = np.concatenate([f.p for f in frames])
    e = np.array([energy(x[k], v[k], tag, g, rho0, l0, dim) for k in range(len(x))])
    fl = tag == Tag.FLUID
    late = p[len(p) // 2 :, fl]
    p99 = float(np.percentile(late, 99)) if late.size else float("nan")
    scale = rho0 * g * 2 * A
    if message is not None:
        kind = "error"
    elif e.max() > 1.02 * e[0]:
        kind = "energy growth"
    elif p99 > 5 * scale:
        kind = "pressure noise"
    else:
        kind = "stable"
    return {
        "a_over_l0": res,
        "courant": courant,
        "mach": mach,
        "dt": sim.dt,
        "kind": kind,
        "energy_max_over_start": float(e.max() / e[0]),
        "p99_over_rho_g_H": p99 / scale,
        "frames": len(x),
        "message": message,
        "wall_s": wall,
    }


COLOURS = {
    "stable": "tab:green",
    "pressure noise": "gold",
    "energy growth": "tab:orange",
    "error": "tab:red",
}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a/l0 = 5 only")
    parser.add_argument("--plot-only", action="store_true", help="redraw results.json")
    args = parser.parse_args(argv)
    if args.plot_only:
        plot(json.loads((HERE / "results.json").read_text()))
        return
    rows = []
    for res in RESOLUTIONS[:1] if args.quick else RESOLUTIONS:
        for mach in MACHS:
            for courant in COURANTS:
                r = one(res, courant, mach)
                rows.append(r)
                print(
                    f"a/l0 = {res:3d}  Ma = {mach:4.2f}  C = {courant:4.2f}  {r['kind']:15s}"
                    f"  E_max/E0 = {r['energy_max_over_start']:.3f}  p99 = {r['p99_over_rho_g_H']:.2f} rho g H"
                    f"  [{r['wall_s']:.0f} s]"
                    + (f"\n    {r['message']}" if r["message"] else ""),
                    flush=True,
                )
    (HERE / "results.json").write_text(json.dumps(rows, indent=2))
    lines = [
        "| a/l0 | Ma | C = c dt/l0 | class | E_max/E0 | p99 / ρgH | solver message |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        msg = (r["message"] or "").split(". To fix")[0]
        lines.append(
            f"| {r['a_over_l0']} | {r['mach']} | {r['courant']} | {r['kind']} | "
            f"{r['energy_max_over_start']:.3f} | {r['p99_over_rho_g_H']:.2f} | {msg} |"
        )
    (HERE / "results.md").write_text("\n".join(lines) + "\n")
    plot(rows)


def plot(rows):
    resolutions = sorted({r["a_over_l0"] for r in rows})
    fig, axes = plt.subplots(
        1,
        len(resolutions),
        figsize=(4.5 * len(resolutions), 3.6),
        dpi=110,
        squeeze=False,
    )
    for ax, res in zip(axes[0], resolutions, strict=True):
        for r in rows:
            if r["a_over_l0"] != res:
                continue
            ax.scatter(
                r["courant"], r["mach"], s=90, c=COLOURS[r["kind"]], edgecolor="k"
            )
        ax.axvline(0.5, color="k", ls="--", lw=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xticks(COURANTS, [str(c) for c in COURANTS])
        ax.set_yticks(MACHS, [str(m) for m in MACHS])
        ax.minorticks_off()
        ax.set_xlabel("acoustic Courant number c dt / l0")
        ax.set_ylabel("Mach number")
        ax.set_title(f"2D dam break, a/l0 = {res} (dashed: the guard)", fontsize=9)
    for kind, colour in COLOURS.items():
        axes[0][0].scatter([], [], c=colour, edgecolor="k", label=kind)
    axes[0][0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(HERE / "stability.png")
    print(f"wrote {HERE / 'results.md'} and stability.png")


if __name__ == "__main__":
    main()
