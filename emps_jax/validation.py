"""Reference cases against published data and exact solutions: the Martin &
Moyce (1952) surge front, still water against rho g H, a floating box and a
held, submerged bridge deck against Archimedes. Each runs a case of ``emps_jax/cases`` through ``Simulation`` and
returns what it measured; ``tests/validation`` asserts on it and the scripts
of ``experiments/`` record and plot it.
"""

from __future__ import annotations

import math

import numpy as np

from . import analysis, config
from .rollout import Simulation
from .state import Tag

MARTIN_MOYCE_A = 0.05715  # Martin & Moyce's column width a, m (2.25 in)
MARTIN_MOYCE_CSV = "martin_moyce_1952_surge_front.csv"


def front_history(
    a_over_l0: int,
    dtype: str,
    t_end: float = 0.2,
    save_dt: float = 0.0025,
    overrides=(),
):
    """Run the 2D dam break (``dam_break_2d``) at a / l0 (and ``overrides``)
    and return (T, Z, stats, sim): T = t sqrt(2 g / a) and Z = x_front / a
    per frame, the run's statistics and the ``Simulation``."""
    a = MARTIN_MOYCE_A
    l0 = a / a_over_l0
    cfg = config.load(
        "dam_break_2d",
        [
            f"numerics.l0={l0}",
            f"numerics.dtype='{dtype}'",
            f"time.t_end={t_end}",
            f"time.save_dt={save_dt}",
            "time.frames_per_chunk=10",
            *overrides,
        ],
    )
    sim = Simulation.from_config(cfg)
    frames, stats = sim.run_to_arrays()
    tag, xs, t = sim.particles.tag, frames["x"], frames["t"]
    z = np.array([analysis.surge_front(x, tag, l0) for x in xs]) / a
    return t * np.sqrt(2 * cfg.physics.g / a), z, stats, sim


def martin_moyce_errors(T, Z, max_shift: float = 0.25) -> tuple[float, float, float]:
    """RMS of Z(T) against Martin & Moyce's front (``data/``), unshifted and
    with the best shift of the experiment by at most ``max_shift`` in T (its
    gate takes time to open): (rms_no_shift, rms_shifted, shift)."""
    data = analysis.load_dataset(MARTIN_MOYCE_CSV)
    return analysis.rms_with_shift(
        np.asarray(T), np.asarray(Z), data["T"], data["Z"], max_shift
    )


def hydrostatic(overrides=()) -> dict:
    """Still water in a tank (``hydrostatic_2d``): pressure at the floor
    against rho g H and the largest fluid speed. Pressures are averaged over
    the second half of the run and over the particles of the central half of
    the width: the bottom fluid row against rho g (H - l0/2), the first wall
    layer against rho g (H + l0/2), their mean (the floor face) against
    rho g H. Returns a dict of measured values (SI units); the keys starting
    with '_' hold the histories (t, floor pressure, largest speed)."""
    cfg = config.load("hydrostatic_2d", list(overrides))
    sim = Simulation.from_config(cfg)
    frames, stats = sim.run_to_arrays()
    tag, l0, g, rho0 = (
        sim.particles.tag,
        cfg.numerics.l0,
        cfg.physics.g,
        cfg.physics.rho0,
    )
    height = sim.particles.fluid_height
    t, x, v, p = (frames[k] for k in ("t", "x", "v", "p"))
    fl = tag == Tag.FLUID
    speed = np.sqrt(np.sum(v[:, fl] ** 2, axis=-1)).max(axis=1)
    settled = t >= 0.5 * t[-1]
    width = cfg.scene.tank[0]
    inner = np.abs(sim.particles.x[:, 0] - 0.5 * width) < 0.25 * width
    rows = np.array(
        [analysis.floor_pressure(x[k], tag, p[k], l0, inner) for k in range(len(t))]
    )
    p_row, p_wall, p_bottom = (
        rows[settled, 0].mean(),
        rows[settled, 1].mean(),
        rows[:, 2],
    )
    expected = rho0 * g * height
    # particles per l0^2 in the bulk: the central half of the width, 3 l0 above
    # the floor to 3 l0 under the fill height (the square lattice holds 1)
    lo, hi = 3 * l0, height - 3 * l0
    band = [
        np.sum(
            fl
            & (np.abs(xk[:, 0] - 0.5 * width) < 0.25 * width)
            & (xk[:, 1] > lo)
            & (xk[:, 1] < hi)
        )
        for xk in x[settled]
    ]
    per_l0_area = float(np.mean(band) * l0 * l0 / (0.5 * width * (hi - lo)))
    scale = np.sqrt(g * height)
    return {
        "l0": l0,
        "particles": len(tag),
        "H": height,
        "p_floor": float(p_bottom[settled].mean()),
        "p_floor_expected": expected,
        "p_floor_error": float(p_bottom[settled].mean() / expected - 1),
        "p_bottom_row_error": float(p_row / (rho0 * g * (height - 0.5 * l0)) - 1),
        "p_bottom_row_error_t0": float(
            rows[0, 0] / (rho0 * g * (height - 0.5 * l0)) - 1
        ),
        "p_wall_layer_error": float(p_wall / (rho0 * g * (height + 0.5 * l0)) - 1),
        "bulk_particles_per_l0_area": per_l0_area,
        "max_speed_all": float(speed.max()),
        "max_speed_settled": float(speed[settled].max()),
        "max_speed_over_sqrt_gH": float(speed.max() / scale),
        "max_speed_settled_over_sqrt_gH": float(speed[settled].max() / scale),
        "wall_s": stats["wall_s"],
        "_t": t,
        "_p_bottom": p_bottom,
        "_speed": speed,
    }


def surface_level(x, l0: float) -> float:
    """Mean height of the highest particle of each l0-wide column of the
    particles x (M, d), plus half a spacing: the free surface, m."""
    vert = x.shape[1] - 1
    cols = np.floor(x[:, :vert] / l0).astype(int)
    keys = cols[:, 0] if vert == 1 else cols[:, 0] * 100_000 + cols[:, 1]
    order = np.lexsort((x[:, vert], keys))
    last = np.r_[keys[order][1:] != keys[order][:-1], True]
    return float(x[:, vert][order][last].mean() + 0.5 * l0)


def zero_pressure_level(z, p) -> tuple[float, float]:
    """Where a straight-line fit of the pressures p (M,) at heights z (M,)
    reaches zero, m, and the fit's slope dp/dz, Pa/m."""
    design = np.vstack([np.ones(len(z)), z]).T
    c, slope = np.linalg.lstsq(design, p, rcond=None)[0]
    return float(-c / slope), float(slope)


def far_from(xy, lo, hi, tank, margin):
    """(...) bool: the points xy (..., 2) lie more than ``margin`` from the
    side walls and from every footprint [lo_k, hi_k] (lo, hi: (B, 2))."""
    ok = np.all((xy > margin) & (xy < np.asarray(tank[:2]) - margin), -1)
    for a, b in zip(lo, hi, strict=True):
        gap = np.maximum(np.maximum(a - xy, xy - b), 0)  # (..., 2)
        ok &= np.hypot(gap[..., 0], gap[..., 1]) > margin
    return ok


def far_levels(x, p, fluid, lo, hi, tank, l0):
    """One 3D frame's still-water levels from the fluid columns more than 2 l0
    from the walls and from every footprint [lo_k, hi_k] (B, 2): the column
    tops (``surface_level``), m; where a line fit of the pressure more than
    3 l0 under them (and 3 l0 above the floor) reaches zero, m; that fit's
    slope dp/dz, Pa/m; and the (N,) mask of the fitted particles."""
    columns = (np.floor(x[:, :2] / l0) + 0.5) * l0
    far = fluid & far_from(columns, lo, hi, tank, 2 * l0)
    top = surface_level(x[far], l0)
    deep = far & (x[:, 2] < top - 3 * l0) & (x[:, 2] > 3 * l0)
    zero, slope = zero_pressure_level(x[deep, 2], p[deep])
    return top, zero, slope, deep


def far_field_levels(frames, fluid, blk, late, cfg) -> dict:
    """3D: ``far_levels`` of the box's ``late`` frames: ``far_top`` and
    ``far_zero_pressure``. Returns {name: (level (F',), box bottom (F',))}, m."""
    l0, tank = cfg.numerics.l0, cfg.scene.tank
    half = 0.5 * (np.asarray(blk.max) - np.asarray(blk.min))
    tops, zeros, bottoms = [], [], []
    for k in np.nonzero(late)[0]:
        com = frames["body_x"][k, 0]
        top, zero, _, _ = far_levels(
            frames["x"][k],
            frames["p"][k],
            fluid,
            [com[:2] - half[:2]],
            [com[:2] + half[:2]],
            tank,
            l0,
        )
        tops.append(top)
        zeros.append(zero)
        bottoms.append(com[2] - half[2])
    bottoms = np.asarray(bottoms)
    return {
        "far_top": (np.asarray(tops), bottoms),
        "far_zero_pressure": (np.asarray(zeros), bottoms),
    }


def floating_box(overrides=(), case: str = "floating_box_2d") -> dict:
    """A floating box (``floating_box_2d``, ``floating_box_3d``): equilibrium
    draft against Archimedes and heave period against 2 pi sqrt(m / k).

    Draft = mean free-surface height away from the box (``surface_level`` of
    the fluid between one and 2.5 box widths from it along x) minus the box's
    bottom face (centre of mass - h/2), averaged over the last quarter of the
    run; Archimedes: (rho_body / rho0) h. In 3D two more levels come from the
    columns more than 2 l0 from every wall and from the box
    (``far_field_levels``: ``draft_error_far_top``,
    ``draft_error_far_zero_pressure``). ``tilt_max_deg``: the box's largest
    rotation (the bottom face is the centre of mass - h/2 while it floats
    upright). Heave period: twice the mean spacing of the zero crossings of
    z_com minus its final mean; expected with m = rho_body B h and
    k = rho0 g B per unit length (added mass neglected). Returns a dict (SI
    units); keys starting with '_' hold the histories."""
    cfg = config.load(case, list(overrides))
    sim = Simulation.from_config(cfg)
    frames, stats = sim.run_to_arrays()
    blk = cfg.scene.bodies[0]
    width, height = blk.max[0] - blk.min[0], blk.max[-1] - blk.min[-1]
    rho_ratio = blk.density / cfg.physics.rho0
    vert = sim.static.dim - 1
    t, z, x = frames["t"], frames["body_x"][:, 0, vert], frames["x"]
    fl = sim.particles.tag == Tag.FLUID
    l0 = cfg.numerics.l0
    centre = 0.5 * (blk.min[0] + blk.max[0])
    surface = []
    for xk in x:
        far = (
            fl
            & (np.abs(xk[:, 0] - centre) > width)
            & (np.abs(xk[:, 0] - centre) < 2.5 * width)
        )
        surface.append(surface_level(xk[far], l0))
    surface = np.asarray(surface)
    late = t >= 0.75 * t[-1]
    draft = float(np.mean(surface[late] - (z[late] - 0.5 * height)))
    expected = rho_ratio * height
    levels = {}
    if vert == 2:  # 3D: the level also away from every wall and the box
        levels = far_field_levels(frames, fl, blk, late, cfg)
    tilt = analysis.rotation_angle_deg(frames["body_q"][:, 0])
    dz = z - z[late].mean()
    crossings = t[1:][np.sign(dz[1:]) != np.sign(dz[:-1])]
    period = (
        float(2 * np.mean(np.diff(crossings))) if len(crossings) > 2 else float("nan")
    )
    period_expected = 2 * math.pi * math.sqrt(rho_ratio * height / cfg.physics.g)
    return {
        "l0": l0,
        "particles": len(sim.particles.tag),
        "box_over_l0": round(height / l0),
        "draft": draft,
        "draft_archimedes": expected,
        "draft_error": draft / expected - 1,
        **{
            f"draft_error_{name}": float(np.mean(level - bottom)) / expected - 1
            for name, (level, bottom) in levels.items()
        },
        "tilt_max_deg": float(tilt.max()),
        "heave_period": period,
        "heave_period_expected_no_added_mass": period_expected,
        "wall_s": stats["wall_s"],
        "_t": t,
        "_z": z,
        "_surface": surface,
        "_height": height,
    }


def submerged_deck_settings(l0: float) -> list[str]:
    """The overrides of ``bridge_section_2d`` that ``submerged_deck`` runs."""
    return [
        f"numerics.l0={l0}",
        "scene.tank=[0.4, 0.26]",
        "bridge.x=0.11",
        "bridge.reservoir_length=0.0",
        "bridge.still_water=0.2",
        "bridge.clearance=-0.12",
        "bridge.bearing_capacity=inf",
        "time.settle=0.3",
        "time.settle_damping=0.003",
        "time.t_end=0.6",
        "time.save_dt=0.05",
    ]


def submerged_deck(l0: float, overrides=()) -> dict:
    """The bridge section's deck (``bridge_section_2d``) held, fully
    submerged in still water 0.2 m deep (soffit 0.08 m, deck top 0.12 m,
    0.08 m under the surface), in a tank 0.4 m long: the fluid's mean vertical
    force over t = 0.1-0.6 s, at every step, after a damped settling of
    0.3 s before t = 0, against Archimedes' rho g V with V = (deck
    particles) l0^2. The self-weight, also in F of (13), is taken out.

    Returns a dict: "error" (F / (rho g V) - 1), "force" and "archimedes"
    N/m, "surface_error" and "surface_force" (the same from the pressure
    integrated over the deck's surface, ``fluid.surface_pressure_force``,
    which carries no self-weight), "particles", "wall_s", and "held_still"
    (the deck never moved)."""
    cfg = config.load(
        "bridge_section_2d", submerged_deck_settings(l0) + list(overrides)
    )
    sim = Simulation.from_config(cfg)
    start = np.asarray(sim.state.bodies.x)
    samples: list[dict] = []
    stats = sim.run(on_probes=samples.append, progress=False)
    t = np.concatenate([s["step"] for s in samples]) * sim.dt
    force = np.concatenate([s["force"][:, -1, 1] for s in samples])
    surface = np.concatenate([s["pressure_force"][:, -1, 1] for s in samples])
    weight = float(sim.params.bodies.mass[-1]) * cfg.physics.g
    deck = int(np.sum(sim.particles.body == sim.static.n_bodies - 1))
    archimedes = cfg.physics.rho0 * cfg.physics.g * deck * l0**cfg.scene.dim
    measured = float((force[t >= 0.1] + weight).mean())
    surface_sum = float(surface[t >= 0.1].mean())
    return {
        "l0": l0,
        "error": measured / archimedes - 1,
        "force": measured,
        "surface_error": surface_sum / archimedes - 1,
        "surface_force": surface_sum,
        "archimedes": archimedes,
        "particles": sim.n_particles,
        "wall_s": stats["wall_s"],
        "held_still": bool(sim.state.bearings.held[-1])
        and np.array_equal(np.asarray(sim.state.bodies.x), start),
    }
