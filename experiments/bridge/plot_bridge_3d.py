"""Pictures of a bridge_3d run: the bore at the piers, the splash, the deck
leaving its bearings (3D views), and the deck's force and motion.

    python experiments/bridge/plot_bridge_3d.py runs/bridge_3d/run.h5 [--out DIR]

Writes bridge_3d.png (three 3D views), bridge_3d_forces.png and
bridge_3d_summary.json (into --out, default experiments/bridge/results).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from emps_jax import io  # noqa: E402
from emps_jax.state import Tag  # noqa: E402

HERE = Path(__file__).parent


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", nargs="?", default="runs/bridge_3d/run.h5")
    parser.add_argument("--out", default=str(HERE / "results"))
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with io.Run.open(args.run) as run:
        cfg, t, tag, b = run.config, run.times, run.tag, run.bodies
        force, held, bx = b["force"][:, -1], b["held"][:, -1], b["x"][:, -1]
        failed = float(b["failed_time"][-1])
        peak_up = float(b["peak_uplift"][-1, -1])
        peak_h = float(b["peak_horizontal"][-1, -1])
        mass = float(b["mass"][-1])
        fail_k = int(np.argmax(~held)) if np.isfinite(failed) else len(t) - 1
        picks = sorted({max(0, fail_k - 3), fail_k + 2, len(t) - 1})
        frames = {k: run.frame(k).x for k in picks}
    weight = mass * cfg.physics.g
    rng = np.random.default_rng(0)
    fluid = np.nonzero(tag == Tag.FLUID)[0]
    fluid = fluid[rng.random(len(fluid)) < 0.35]
    pier = np.nonzero(tag == Tag.WALL)[0]
    deck = np.nonzero(tag == Tag.RIGID)[0]
    fig = plt.figure(figsize=(12, 6.4), dpi=100)
    y_mid = cfg.bridge.span_length * (cfg.bridge.spans // 2) + 0.5 * (
        cfg.scene.tank[1] - cfg.bridge.spans * cfg.bridge.span_length
    )  # a pier line near the middle of the bridge
    for n, k in enumerate(picks):
        # side view of a slice through a pier: the splash and the lift-off
        side = fig.add_subplot(2, len(picks), len(picks) + n + 1)
        x = frames[k]
        cut = np.abs(x[:, 1] - y_mid) < 0.03
        for kind, colour, size in (
            (Tag.WALL, "0.45", 1.5),
            (Tag.FLUID, "tab:blue", 1.0),
            (Tag.RIGID, "tab:red", 3.0),
        ):
            m = cut & (tag == kind)
            side.scatter(x[m, 0], x[m, 2], s=size, c=colour, lw=0)
        side.set_xlim(0.3, cfg.scene.tank[0])
        side.set_ylim(-0.02, 0.35)
        side.set_aspect("equal")
        side.set_title(
            f"slice |y - {y_mid:.2f} m| < 0.03 m (through a pier)", fontsize=8
        )
        side.tick_params(labelsize=6)
        ax = fig.add_subplot(2, len(picks), n + 1, projection="3d")
        x = frames[k]
        # piers only (tank walls left out): wall particles above the floor and
        # inside the channel
        inner = (
            (x[pier, 2] > 0)
            & (x[pier, 1] > 0.02)
            & (x[pier, 1] < cfg.scene.tank[1] - 0.02)
        )
        inner &= x[pier, 0] > 0.02
        inner &= x[pier, 0] < cfg.scene.tank[0] - 0.02
        p = pier[inner]
        ax.scatter(x[p, 0], x[p, 1], x[p, 2], s=1, c="0.4", depthshade=False)
        ax.scatter(
            x[fluid, 0],
            x[fluid, 1],
            x[fluid, 2],
            s=0.3,
            c=x[fluid, 2],
            cmap="Blues",
            vmin=-0.1,
            vmax=0.3,
            depthshade=False,
            alpha=0.5,
        )
        ax.scatter(
            x[deck, 0], x[deck, 1], x[deck, 2], s=2, c="tab:red", depthshade=False
        )
        ax.set_xlim(0, cfg.scene.tank[0])
        ax.set_ylim(0, cfg.scene.tank[1])
        ax.set_zlim(0, 0.35)
        ax.set_box_aspect((cfg.scene.tank[0], cfg.scene.tank[1], 0.35))
        ax.view_init(elev=16, azim=-62)
        state = "held" if held[k] else "bearings failed"
        ax.set_title(f"t = {t[k]:.2f} s ({state})", fontsize=9)
        ax.tick_params(labelsize=6)
    fig.tight_layout()
    fig.savefig(out / "bridge_3d.png")
    plt.close(fig)

    fig, axes = plt.subplots(2, 1, figsize=(6, 4.5), dpi=110, sharex=True)
    axes[0].plot(t, force[:, 0], label="F_x")
    axes[0].plot(t, force[:, 2], label="F_v (fluid + weight)")
    axes[0].axhline(
        cfg.bridge.bearing_capacity * weight,
        color="tab:red",
        ls="--",
        lw=1,
        label="F_d",
    )
    axes[0].set_ylabel("force on the deck (N)")
    axes[0].legend(fontsize=7)
    axes[1].plot(t, bx[:, 0] - bx[0, 0], label="x - x0")
    axes[1].plot(t, bx[:, 2] - bx[0, 2], label="z - z0")
    axes[1].set_ylabel("deck displacement (m)")
    axes[1].set_xlabel("t (s)")
    axes[1].legend(fontsize=7)
    for ax in axes:
        if np.isfinite(failed):
            ax.axvline(failed, color="tab:red", lw=0.8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "bridge_3d_forces.png")
    plt.close(fig)
    summary = {
        "particles": int(len(tag)),
        "counts": {Tag(v).name.lower(): int(np.sum(tag == v)) for v in np.unique(tag)},
        "l0": cfg.numerics.l0,
        "t_end": float(t[-1]),
        "weight_N": weight,
        "capacity_N": cfg.bridge.bearing_capacity * weight,
        "peak_uplift_N": peak_up,
        "peak_horizontal_N": peak_h,
        "failed_time_s": failed if np.isfinite(failed) else None,
        "deck_displacement_end_m": (bx[-1] - bx[0]).tolist(),
    }
    (out / "bridge_3d_summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
