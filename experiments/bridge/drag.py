"""A held deck in the quasi-steady phase of a bore: drag against the Japanese
highway-bridge specification, uplift against hydrostatics.

The deck of bridge_section_2d is held (F_d = inf) in a bore that submerges
it. Over the quasi-steady window (0.3 s long, from 0.15 s after the bore
reaches the deck, so that the impact is over) the mean horizontal force
is compared with 1/2 rho C_d u^2 D_w, C_d = 2.1 - 0.1 B/D (1 <= B/D < 8, JRA),
u (window mean) and the flow depth h (window median) measured at a gauge
0.25 m upstream of the deck, D_w = min(D, h - soffit) the wetted depth of
the deck face. The mean vertical fluid force is set beside the buoyancy of
the deck's particles below h (the single-phase solver floods the chambers
between the girders, so no trapped air) and the lift coefficient it implies,
C_L = (F_z - rho g V_w) / (1/2 rho u^2 B).

Two further readings of the same force, because the gauge upstream sees a
flow the deck has already slowed and dammed:

* the reference flow of drag coefficients is the undisturbed one, so a
  second run with the deck lifted clear of the water (``bridge.clearance``
  = ``--lifted``, default UNDISTURBED_CLEARANCE) measures u and h at the
  deck's centre over the same window, and the ratio is also given with that
  u;
* a fully submerged deck spanning a 2D channel holds back the water: the
  hydrostatic share of F_x, rho g times the integral over the deck's depth of
  the head difference between the gauge upstream and one as far downstream
  of the deck, is reported beside it.

    python experiments/bridge/drag.py [--set KEY=VALUE ...]

Writes results/NAME.json and NAME.png here (``--name``, default drag).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from emps_jax import analysis, bridge, config  # noqa: E402
from emps_jax.rollout import Simulation  # noqa: E402

HERE = Path(__file__).parent
DEFAULT = [
    "bridge.reservoir_height=0.3",
    "bridge.bearing_capacity=inf",
    "time.t_end=1.0",
    "time.save_dt=0.005",
]


UNDISTURBED_CLEARANCE = 0.15  # m above still water: clear of the 0.19 m flow
GAUGE_OFFSET = 0.25  # m upstream of the deck (and downstream of it)


def gauges(sim, frames, positions, l0) -> np.ndarray:
    """(F, G, 2) depth and mean u at each gauge x of ``positions``."""
    tag = sim.particles.tag
    return np.array(
        [
            [analysis.gauge(x, v, tag, xg, l0) for xg in positions]
            for x, v in zip(frames["x"], frames["v"], strict=True)
        ]
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", action="append", default=[])
    parser.add_argument("--name", default="drag", help="results/NAME.json, NAME.png")
    parser.add_argument(
        "--lifted",
        type=float,
        default=UNDISTURBED_CLEARANCE,
        help="bridge.clearance (m) of the run without the deck in the flow",
    )
    args = parser.parse_args(argv)
    cfg = config.load("bridge_section_2d", DEFAULT + args.set)
    sim = Simulation.from_config(cfg)
    frames, stats = sim.run_to_arrays(progress=True)
    b, l0, g, rho = cfg.bridge, cfg.numerics.l0, cfg.physics.g, cfg.physics.rho0
    t = frames["t"]
    x_gauge = b.x - GAUGE_OFFSET
    x_down = b.x + b.deck_width + GAUGE_OFFSET
    both = gauges(sim, frames, [x_gauge, x_down], l0)
    hu, hu_down = both[:, 0], both[:, 1]
    lifted = config.load(
        "bridge_section_2d",
        DEFAULT + args.set + [f"bridge.clearance={args.lifted}"],
    )
    free_sim = Simulation.from_config(lifted)
    free_frames, _ = free_sim.run_to_arrays(progress=True)
    hu_free = gauges(free_sim, free_frames, [b.x + 0.5 * b.deck_width], l0)[:, 0]
    bore = analysis.dam_break_bore(b.reservoir_height, b.still_water, g)
    arrived = hu[:, 0] > b.still_water + 0.5 * (bore["h_m"] - b.still_water)
    t_arrive = float(t[np.argmax(arrived)])
    # skip the bore's impact on the deck: it reaches the deck (x_gauge -> x)
    # at about its speed U, then give the impact 0.15 s to pass
    t0 = t_arrive + (b.x - x_gauge) / bore["U"] + 0.15
    window = (t >= t0) & (t <= t0 + 0.3)
    # depths as window medians: a gauge reads the highest particle, and
    # splashes thrown over the deck land as spikes downstream of it
    h, u = np.median(hu[window, 0]), hu[window, 1].mean()
    z_s = bridge.soffit(b, l0)
    deck = sim.particles.x[sim.particles.body == 0]
    depth = deck[:, 1].max() + 0.5 * l0 - z_s
    wetted = float(np.clip(h - z_s, 0.0, depth))
    cd = analysis.drag_coefficient_jra(b.deck_width, depth)
    f_est = 0.5 * rho * cd * u * u * wetted
    h_free, u_free = np.median(hu_free[window, 0]), hu_free[window, 1].mean()
    lifted_soffit = bridge.soffit(lifted.bridge, l0)
    if h_free > lifted_soffit - l0:
        raise SystemExit(
            f"the lifted deck (soffit {lifted_soffit:.3g} m) is not clear of the "
            f"undisturbed flow ({h_free:.3g} m deep): raise --lifted"
        )
    wetted_free = float(np.clip(h_free - z_s, 0.0, depth))
    f_free = 0.5 * rho * cd * u_free * u_free * wetted_free
    h_down = np.median(hu_down[window, 0])
    f_head = float(analysis.hydrostatic_push(h, h_down, z_s, z_s + depth, rho, g))
    mass = float(sim.params.bodies.mass[0])
    fx = frames["body_force"][:, 0, 0]
    fz_fluid = frames["body_force"][:, 0, 1] + mass * g
    fx_mean, fz_mean = float(fx[window].mean()), float(fz_fluid[window].mean())
    v_wet = float(np.sum(deck[:, 1] < h)) * l0**2
    buoyancy = rho * g * v_wet
    c_l = (fz_mean - buoyancy) / (0.5 * rho * u * u * b.deck_width)
    result = {
        "settings": DEFAULT + args.set,
        "bore_stoker": bore,
        "t_arrive_s": t_arrive,
        "window_s": [t0, t0 + 0.3],
        "gauge_x_m": x_gauge,
        "u_m_s": float(u),
        "h_m": float(h),
        "deck_B_m": b.deck_width,
        "deck_D_m": float(depth),
        "wetted_depth_m": wetted,
        "C_d_JRA": cd,
        "F_x_mean_N_per_m": fx_mean,
        "F_x_JRA_N_per_m": f_est,
        "ratio_F_x_sim_over_JRA": fx_mean / f_est if f_est > 0 else None,
        "undisturbed_at_deck": {
            "clearance_m": args.lifted,
            "u_m_s": float(u_free),
            "h_m": float(h_free),
            "wetted_depth_m": wetted_free,
            "F_x_JRA_N_per_m": float(f_free),
            "ratio_F_x_sim_over_JRA": fx_mean / f_free if f_free > 0 else None,
        },
        "head_difference": {
            "gauge_down_x_m": x_down,
            "h_down_m": float(h_down),
            "dh_m": float(h - h_down),
            "F_x_hydrostatic_N_per_m": f_head,
            "F_x_rest_N_per_m": fx_mean - f_head,
            "ratio_rest_over_JRA_undisturbed": (fx_mean - f_head) / f_free
            if f_free > 0
            else None,
        },
        "F_z_fluid_mean_N_per_m": fz_mean,
        "buoyancy_of_wetted_particles_N_per_m": buoyancy,
        "implied_C_L": float(c_l),
        "weight_N_per_m": mass * g,
        "particles": sim.n_particles,
        "wall_s": stats["wall_s"],
        "series": {
            "t": t.tolist(),
            "F_x": fx.tolist(),
            "F_z_fluid": fz_fluid.tolist(),
            "gauge_h": hu[:, 0].tolist(),
            "gauge_u": hu[:, 1].tolist(),
            "gauge_down_h": hu_down[:, 0].tolist(),
            "undisturbed_h": hu_free[:, 0].tolist(),
            "undisturbed_u": hu_free[:, 1].tolist(),
        },
    }
    out = HERE / "results"
    out.mkdir(exist_ok=True)
    (out / f"{args.name}.json").write_text(json.dumps(result, indent=2))
    print(json.dumps({k: v for k, v in result.items() if k != "series"}, indent=2))
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True, dpi=110)
    axes[0].plot(t, fx, lw=0.8, label="F_x (frame means)")
    axes[0].axhline(
        f_est, color="tab:red", ls="--", lw=1, label="1/2 rho C_d u^2 D_w (JRA)"
    )
    axes[0].axhline(
        f_free, color="tab:green", ls="--", lw=1, label="same, u without the deck"
    )
    axes[0].axhline(fx_mean, color="k", lw=1, label="window mean")
    axes[0].set_ylabel("F_x (N/m)")
    axes[0].legend(fontsize=7)
    axes[1].plot(t, hu[:, 0], lw=0.8, label="depth at gauge (m)")
    axes[1].plot(t, hu[:, 1] / 10, lw=0.8, label="u at gauge / 10 (m/s)")
    axes[1].plot(t, hu_down[:, 0], lw=0.8, label="depth downstream (m)")
    axes[1].plot(
        free_frames["t"], hu_free[:, 0], lw=0.8, ls="--", label="depth, no deck (m)"
    )
    axes[1].plot(
        free_frames["t"],
        hu_free[:, 1] / 10,
        lw=0.8,
        ls="--",
        label="u, no deck / 10 (m/s)",
    )
    axes[1].axhline(z_s, color="0.5", ls=":", lw=1, label="soffit")
    axes[1].set_xlabel("t (s)")
    axes[1].legend(fontsize=7)
    for ax in axes:
        ax.axvspan(*result["window_s"], color="0.9")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / f"{args.name}.png")
    print(f"wrote {out / args.name}.json and .png")


if __name__ == "__main__":
    main()
