"""Pictures and numbers of a bridge run: force histories, snapshots, summary.

    python experiments/bridge/plot_bridge.py runs/bridge_section_2d/run.h5 [--out DIR]

Writes ``forces.png`` (horizontal force, net uplift F_v against the capacity
F_d, moment about the span axis, the failure time), ``snapshots.png`` (the
deck region at four times) and ``summary.json`` beside the run (or in --out).
Forces are per metre of bridge in 2D; each frame's value is the mean over
the steps since the previous frame.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from emps_jax import analysis, bridge, io  # noqa: E402
from emps_jax.state import Tag  # noqa: E402


def load(path):
    with io.Run.open(path) as run:
        frames = [run.frame(k) for k in range(run.n_frames)]
        out = {
            "cfg": run.config,
            "t": run.times,
            "tag": run.tag,
            "l0": run.l0,
            "dt": run.dt,
        }
        b = run.bodies
        for k in ("force", "torque", "held", "x", "peak_uplift", "peak_horizontal"):
            out[k] = b[k][:, -1]  # the superstructure is the last body
        out["mass"] = float(b["mass"][-1])
        out["failed_time"] = float(b["failed_time"][-1])
    for name in ("x", "v", "p"):
        out[f"{name}_all"] = np.stack([getattr(f, name) for f in frames])
    return out


def summary(run) -> dict:
    cfg = run["cfg"]
    b, g = cfg.bridge, cfg.physics.g
    weight = run["mass"] * g
    dim = cfg.scene.dim
    bore = analysis.dam_break_bore(b.reservoir_height, b.still_water, g)
    x_gauge = b.x - 0.1  # 0.1 m upstream of the deck
    depth = [
        analysis.gauge(x, v, run["tag"], x_gauge, run["l0"])
        for x, v in zip(run["x_all"], run["v_all"], strict=True)
    ]
    fv = run["force"][:, dim - 1]
    return {
        "case": cfg.name,
        "reservoir_height_m": b.reservoir_height,
        "still_water_m": b.still_water,
        "stoker_bore_height_above_still_water_m": bore["h_m"] - b.still_water,
        "stoker_bore_speed_m_s": bore["U"],
        "gauge_x_m": x_gauge,
        "gauge_max_depth_m": max(d for d, _ in depth),
        "weight_N": weight,
        "capacity_N": b.bearing_capacity * weight,
        "peak_uplift_N": float(run["peak_uplift"][-1]),
        # frame 0 holds no load yet; frame values are means over the interval
        "peak_uplift_frame_means_N": float(fv[1:][run["held"][1:]].max()),
        "peak_horizontal_N": float(run["peak_horizontal"][-1]),
        "failed": bool(np.isfinite(run["failed_time"])),
        "failed_time_s": run["failed_time"],
        "per_metre": dim == 2,
    }


def plot_forces(run, s, path):
    cfg = run["cfg"]
    dim = cfg.scene.dim
    t, force, torque = run["t"], run["force"], run["torque"]
    span_axis = 2 if dim == 2 else 1
    unit = "N/m" if dim == 2 else "N"
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True, dpi=110)
    axes[0].plot(t, force[:, 0], lw=1)
    axes[0].set_ylabel(f"F_x ({unit})")
    axes[1].plot(t, force[:, dim - 1], lw=1, label="F_v (fluid + weight)")
    axes[1].plot(
        t, force[:, dim - 1] + s["weight_N"], lw=0.8, alpha=0.7, label="fluid only"
    )
    axes[1].axhline(s["capacity_N"], color="tab:red", ls="--", lw=1, label="F_d")
    axes[1].axhline(-s["weight_N"], color="0.5", ls=":", lw=1, label="-W")
    axes[1].set_ylabel(f"vertical ({unit})")
    axes[1].legend(fontsize=7, loc="upper left")
    axes[2].plot(t, torque[:, span_axis], lw=1)
    axes[2].set_ylabel(f"moment ({unit[:-2] or 'N'} m{'/m' if dim == 2 else ''})")
    axes[2].set_xlabel("t (s)")
    for ax in axes:
        if s["failed"]:
            ax.axvline(s["failed_time_s"], color="tab:red", lw=0.8)
        ax.grid(alpha=0.3)
    state = (
        f"bearings failed at t = {s['failed_time_s']:.3f} s"
        if s["failed"]
        else "deck held"
    )
    axes[0].set_title(
        f"{cfg.name}: h0 = {cfg.bridge.reservoir_height} m; {state}", fontsize=9
    )
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_snapshots(run, path, times=None):
    cfg = run["cfg"]
    b, l0 = cfg.bridge, run["l0"]
    t = run["t"]
    if times is None:
        end = s_fail if np.isfinite(s_fail := run["failed_time"]) else t[-1]
        times = np.linspace(0.35 * end, min(t[-1], end + 0.25), 4)
    tag = run["tag"]
    vert = cfg.scene.dim - 1
    z_top = bridge.soffit(b, l0) + b.girder_depth + 0.1
    fig, axes = plt.subplots(len(times), 1, figsize=(7, 2.0 * len(times)), dpi=110)
    for ax, tt in zip(axes, times, strict=True):
        k = int(np.argmin(np.abs(t - tt)))
        x, p = run["x_all"][k], run["p_all"][k]
        solid = (tag == Tag.WALL) | (tag == Tag.DUMMY)
        ax.scatter(x[solid, 0], x[solid, vert], s=0.5, c="0.6", lw=0)
        fl = tag == Tag.FLUID
        ax.scatter(
            x[fl, 0],
            x[fl, vert],
            s=1.0,
            c=p[fl],
            cmap="Blues",
            lw=0,
            vmin=-1e3,
            vmax=2e3,
        )
        rb = tag == Tag.RIGID
        ax.scatter(x[rb, 0], x[rb, vert], s=2, c="tab:red", lw=0)
        ax.set_xlim(b.x - 0.45, b.x + b.deck_width + 0.3)
        ax.set_ylim(0, max(z_top, b.reservoir_height))
        ax.set_aspect("equal")
        ax.set_title(f"t = {t[k]:.2f} s", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", nargs="?", default="runs/bridge_section_2d/run.h5")
    parser.add_argument("--out", help="output directory (default: beside the run)")
    args = parser.parse_args(argv)
    run = load(args.run)
    out = Path(args.out or Path(args.run).parent)
    out.mkdir(parents=True, exist_ok=True)
    s = summary(run)
    plot_forces(run, s, out / "forces.png")
    plot_snapshots(run, out / "snapshots.png")
    (out / "summary.json").write_text(json.dumps(s, indent=2))
    print(json.dumps(s, indent=2))
    print(f"plots: {out / 'forces.png'}, {out / 'snapshots.png'}")


if __name__ == "__main__":
    main()
