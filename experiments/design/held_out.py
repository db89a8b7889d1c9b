"""Does a section tuned on one ensemble of bores carry less on another?

Training (l0 = 8 mm, the section of ``common.py``, float64): an ensemble of
reservoir heights h0 x seeds of a +-0.05 l0 jitter of the fluid's start,
pre-run with the deck held (``design.prepare_ensemble``) to just before the
bore reaches the deck. Objective: the ensemble mean of the smooth peak
uplift (log-mean-exp of the raw F_v at T = 0.2 W) over ``--window`` steps
(the whole impact: in a development run of 4 members the peaks came
450-1030 steps after the start).
The exact pathwise derivative over so many steps is dominated by the chaotic
flow's exponentially growing tangent (``horizon.py``: it follows the
averaged objective for about 200 steps). A truncated one (``--gradient
truncated``: ``Setup.truncate``, the fluid's tangent cut every
``--truncate`` steps) is biased: it moves the deck through a fluid that
may not make way (docs/design.md). So by default the loop descends along
central differences of the ensemble objective at +-``--fd-step`` scaled
units along each lever (the value and 6 differences: 7 forward batches an
iteration). Adam over three
levers of the design family, in scaled units (mm, mm, %):

* girder depth at a fixed road level (clearance = top - depth),
* overhang (at the fixed deck width this is the girder spacing too),
* cross-slope (the offshore edge up for positive values),

projected after each step onto ``BOUNDS`` (inside ``DesignFamily.bounds``).
The design kept is the iterate with the lowest training objective (chosen on
training data only).

Held out: the baseline and the kept design re-simulated, as one batch each,
on heights (between the training ones) and seeds not in the training
ensemble, over the whole impact
(``--horizon`` s, not the training window), at the training l0 and at a
finer one (``--fine``; there the designs' numbers are applied to that
lattice's family, so the 6 mm webs are stretched from its own 36 mm lattice
depth and its snapped overhang). Per member: the hard peak of the raw F_v, the peak
of the bearings' 2 ms low-pass, the peak |F_h|, the uplift impulse. The
difference is paired (the same members for both designs); its standard
error is that of the members' differences. Failure probability: the
held-out members' mean of P(F_d < filtered peak) for a lognormal capacity
F_d (median 0.5 W, beta 0.4, as ``fragility.py``).

    python experiments/design/held_out.py [--iterations 6] [--window 1100]
    python experiments/design/held_out.py --gradient truncated --fd-step 1 \
        --iterations 2 --out /tmp/truncated   # results/held_out_truncated.log

Writes results/held_out.json, results/held_out.md and held_out.png here.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import common
import jax
import jax.numpy as jnp
import matplotlib
import numpy as np
import optax

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from emps_jax import batch, config  # noqa: E402
from emps_jax import design as D  # noqa: E402

HERE = Path(__file__).parent
JITTER = 0.05  # l0
T_START = 0.135  # s: the tallest training member's bore about 2 l0 from the deck
TRAIN_HEIGHTS = [0.20, 0.21, 0.22, 0.23]  # m
TRAIN_SEEDS = [1, 2]
HELD_HEIGHTS = [0.205, 0.215, 0.225, 0.235]  # m, none of them trained on
HELD_SEEDS = [11, 12, 13, 14]
# scaled levers: girder depth (mm, road level held), overhang (mm), cross-slope (%)
SCALE = np.array([1e-3, 1e-3, 1e-2])
BOUNDS = np.array([[-8.0, 8.0], [-12.0, 20.0], [-6.0, 6.0]])
LEVERS = ("girder depth (mm)", "overhang (mm)", "cross-slope (%)")
MEDIAN, BETA = 0.5, 0.4  # capacity F_d, deck weights
OBJ = D.Objective(temperature=0.2)


def to_design(d0: D.Design, z) -> D.Design:
    """The design at scaled lever values z (3,) from the baseline d0."""
    dz = z[0] * SCALE[0]
    return d0.replace(
        girder_depth=d0.girder_depth + dz,
        clearance=d0.clearance - dz,
        overhang=d0.overhang + z[1] * SCALE[1],
        cross_slope=d0.cross_slope + z[2] * SCALE[2],
    )


def ensemble(cfg, heights, seeds, t_start):
    """(case, the members' start states, pre-run s); members height-major."""
    hs = [h for h in heights for _ in seeds]
    ss = list(seeds) * len(heights)
    t0 = time.perf_counter()
    case = D.prepare_ensemble(cfg, hs, ss, t_start=t_start)
    t_pre = time.perf_counter() - t0
    return case, [case.member(b).state for b in range(case.members)], t_pre


def smallest_gap(family, starts, design) -> float:
    """Smallest deck-fluid distance over the members' start states, l0."""
    return min(family.fluid_gap(design, state) for state in starts)


def train(case, starts, args, out_dir: Path) -> list[dict]:
    """The adam history over the training ensemble, written after every
    iteration to results/held_out_history.json. ``args.gradient``: "fd"
    (central differences of the ensemble objective at +-``args.fd_step``
    along each lever: 6 forward batches) or "truncated" (reverse mode with
    the fluid's tangent cut every ``args.truncate`` steps, and at the first
    iterate the differences beside it)."""
    d0 = case.default
    truncate = args.truncate if args.gradient == "truncated" else 0
    setup = D.Setup.of(case, args.window, 25, truncate=truncate)

    def f(z, params0, state0, nbr0):
        return D.objective(to_design(d0, z), params0, state0, nbr0, setup, OBJ)

    fwd = jax.jit(f)
    vg = jax.jit(jax.value_and_grad(f, has_aux=True))

    def differences(z, h):
        g = np.zeros(3)
        for k in range(3):
            e = np.zeros(3)
            e[k] = h
            plus = float(fwd(jnp.asarray(z + e), *case.start)[0])
            minus = float(fwd(jnp.asarray(z - e), *case.start)[0])
            g[k] = (plus - minus) / (2 * h)
        return g

    opt = optax.adam(args.lr)
    z = jnp.zeros(3)
    state = opt.init(z)
    history = []
    for it in range(args.iterations + 1):
        design = case.family.check(jax.tree.map(float, to_design(d0, z)))
        t0 = time.perf_counter()
        if args.gradient == "truncated":
            (value, aux), g = vg(z, *case.start)
            g = np.asarray(jax.block_until_ready(g))
        else:
            value, aux = fwd(z, *case.start)
            g = differences(np.asarray(z), args.fd_step)
        row = {
            "iteration": it,
            "z": np.asarray(z).tolist(),
            "design": design.as_dict(),
            "J": float(value),
            "mean_hard_peak": float(aux["ensemble_mean"]["peak_uplift"]),
            "grad": g.tolist(),
            "fluid_gap_l0": smallest_gap(case.family, starts, design),
            "ok": (not bool(aux["overflow"])) and not np.any(np.asarray(aux["error"])),
            "wall_s": time.perf_counter() - t0,
        }
        history.append(row)
        print(
            f"{it:3d} z {np.round(row['z'], 3)}: J {row['J']:.3f} N/m, mean hard peak "
            f"{row['mean_hard_peak']:.2f}, grad {np.round(row['grad'], 3)}, gap "
            f"{row['fluid_gap_l0']:.2f} l0 ({row['wall_s']:.0f} s)",
            flush=True,
        )
        if it == 0 and args.gradient == "truncated":
            fd = differences(np.asarray(z), args.fd_step)
            row["fd_check"] = {"h_scaled": args.fd_step, "fd": fd.tolist()}
            print(f"  central differences {np.round(fd, 3)}", flush=True)
        (out_dir / "held_out_history.json").write_text(json.dumps(history, indent=1))
        if it == args.iterations:
            break
        updates, state = opt.update(jnp.asarray(g), state, z)
        z = jnp.clip(optax.apply_updates(z, updates), BOUNDS[:, 0], BOUNDS[:, 1])
    return history


def evaluate(case, starts, designs: dict, horizon: float) -> dict:
    """{name: per-member loads} of each design over ``horizon`` s."""
    dt = float(np.asarray(case.params.dt)[0])
    chunk = 25
    n = max(chunk, int(round(horizon / dt / chunk)) * chunk)
    setup = D.Setup.of(case, n, chunk)
    run = jax.jit(lambda d, *s: D.rollout(d, *s, setup))
    fam, w = case.family, case.family.weight
    raw = D.Objective(temperature=OBJ.temperature)
    filtered = D.Objective(
        temperature=OBJ.temperature, signal="filtered", alpha=case.alpha
    )
    out = {}
    for name, design in designs.items():
        fam.check(design)
        t0 = time.perf_counter()
        tr = jax.block_until_ready(run(design.astype(jnp.float64), *case.start))
        if np.any(np.asarray(tr.overflow)) or np.any(np.asarray(tr.error)):
            raise RuntimeError(f"{name}: list overflow or error flags {tr.error}")
        r = jax.vmap(lambda t: D.objectives(t, raw, w))(tr)
        fl = jax.vmap(lambda t: D.objectives(t, filtered, w))(tr)
        filt_peak = np.asarray(fl["peak_uplift"])
        out[name] = {
            "peak_uplift": np.asarray(r["peak_uplift"]).tolist(),
            "filtered_peak_uplift": filt_peak.tolist(),
            "peak_horizontal": np.asarray(r["peak_horizontal"]).tolist(),
            "filtered_peak_horizontal": np.asarray(fl["peak_horizontal"]).tolist(),
            "uplift_impulse": np.asarray(r["uplift_impulse"]).tolist(),
            "p_fail": batch.fragility(filt_peak / w, MEDIAN, BETA).tolist(),
            "fluid_gap_l0": smallest_gap(case.family, starts, design),
            "wall_s": time.perf_counter() - t0,
        }
        print(
            f"  {name}: mean peak {np.mean(out[name]['peak_uplift']):.1f}, filtered "
            f"{np.mean(filt_peak):.1f} N/m ({out[name]['wall_s']:.0f} s)",
            flush=True,
        )
    return {"steps": n, "dt_s": dt, "weight_N_per_m": w, "loads": out}


def paired(base, new) -> dict:
    """Means, spreads and the paired difference of two designs' member values."""
    a, b = np.asarray(base, float), np.asarray(new, float)
    d = b - a
    se = lambda x: float(np.std(x, ddof=1) / np.sqrt(len(x)))  # noqa: E731
    return {
        "baseline_mean": float(a.mean()),
        "baseline_std": float(a.std(ddof=1)),
        "design_mean": float(b.mean()),
        "design_std": float(b.std(ddof=1)),
        "difference": float(d.mean()),
        "difference_se_paired": se(d),
        "difference_se_unpaired": float(
            np.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b))
        ),
        "reduction": float(-d.mean() / a.mean()),
    }


QUANTITIES = (
    ("peak_uplift", "peak F_v, raw, N/m"),
    ("filtered_peak_uplift", "peak F_v, 2 ms low-pass, N/m"),
    ("peak_horizontal", "peak abs F_h, raw, N/m"),
    ("filtered_peak_horizontal", "peak abs F_h, 2 ms low-pass, N/m"),
    ("uplift_impulse", "uplift impulse, N s/m"),
    ("p_fail", "P(fail), F_d lognormal (0.5 W, 0.4)"),
)


def table(out: dict) -> str:
    kept = out["kept"]
    lines = [
        "# A design tuned on one ensemble, re-simulated on another",
        "",
        "`python experiments/design/held_out.py`: training "
        f"{len(out['train']['heights_m']) * len(out['train']['seeds'])} members "
        f"(h0 {out['train']['heights_m'][0]}-"
        f"{out['train']['heights_m'][-1]} m x seeds {out['train']['seeds']}) at l0 = "
        f"{out['train']['l0_m'] * 1e3:g} mm over {out['train']['window']} steps; "
        f"held out: {len(out['held_heights_m']) * len(out['held_seeds'])} members "
        f"(h0 {out['held_heights_m']} m x seeds {out['held_seeds']}) over "
        f"{out['horizon_s']} s, at each l0 below. Kept: iteration {kept['iteration']}, "
        + ", ".join(f"{k} {v:.4g}" for k, v in kept["design"].items())
        + " (baseline "
        + ", ".join(f"{k} {v:.4g}" for k, v in out["baseline"].items())
        + ").",
        "",
        "| l0 | quantity | baseline mean +- std | kept design mean +- std | "
        "difference +- paired SE | reduction |",
        "|---|---|---|---|---|---|",
    ]
    for l0, res in out["held_out"].items():
        for key, label in QUANTITIES:
            s = res["stats"][key]
            lines.append(
                f"| {float(l0) * 1e3:g} mm | {label} | {s['baseline_mean']:.3g} +- "
                f"{s['baseline_std']:.2g} | {s['design_mean']:.3g} +- {s['design_std']:.2g} | "
                f"{s['difference']:+.3g} +- {s['difference_se_paired']:.2g} | "
                f"{s['reduction']:+.1%} |"
            )
    lines += [
        "",
        "Training history:",
        "",
        "| iteration | z (mm, mm, %) | J, N/m | mean hard peak, N/m | gap, l0 | s |",
        "|---|---|---|---|---|---|",
    ]
    for r in out["history"]:
        lines.append(
            f"| {r['iteration']} | {', '.join(f'{v:+.2f}' for v in r['z'])} | "
            f"{r['J']:.2f} | {r['mean_hard_peak']:.1f} | {r['fluid_gap_l0']:.2f} | "
            f"{r['wall_s']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def plot(out: dict, shapes: dict, path: Path) -> None:
    fig, ax = plt.subplots(1, 4, figsize=(19, 4.2))
    h = out["history"]
    it = [r["iteration"] for r in h]
    ax[0].plot(it, [r["J"] for r in h], "o-", label="training J (smooth peak)")
    ax[0].plot(it, [r["mean_hard_peak"] for r in h], "s--", label="mean hard peak")
    ax[0].axvline(out["kept"]["iteration"], color="k", lw=0.8, ls=":")
    ax[0].set_xlabel("adam iteration")
    ax[0].set_ylabel("N/m (training window)")
    ax[0].legend(fontsize=8)
    for name, (x, colour) in shapes.items():
        ax[1].plot(
            x[:, 0] * 1e3,
            x[:, 1] * 1e3,
            "s",
            ms=4,
            mfc="none",
            color=colour,
            label=name,
        )
    ax[1].set_aspect("equal")
    ax[1].set_xlabel("x, mm")
    ax[1].set_ylabel("z, mm")
    ax[1].set_title("deck particles (flow from the left)")
    ax[1].legend(fontsize=8)
    for a, key, label in (
        (ax[2], "peak_uplift", "raw"),
        (ax[3], "filtered_peak_uplift", "2 ms low-pass"),
    ):
        pos = 0
        ticks, labels = [], []
        for l0, res in out["held_out"].items():
            for name, colour in (("baseline", "C0"), ("kept", "C3")):
                v = np.asarray(res["loads"][name][key])
                a.boxplot([v], positions=[pos], widths=0.6, showfliers=False)
                jitter = np.random.default_rng(0).uniform(-0.2, 0.2, len(v))
                a.plot(pos + jitter, v, ".", color=colour)
                ticks.append(pos)
                labels.append(f"{name}\n{float(l0) * 1e3:g} mm")
                pos += 1
            pos += 0.5
        a.set_xticks(ticks, labels, fontsize=8)
        a.set_ylabel(f"peak F_v ({label}), N/m")
        a.set_title(f"held-out members, {label}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def shapes_of(family, d0, kept) -> dict:
    return {
        "baseline": (np.asarray(family.positions(d0)), "C0"),
        "kept": (np.asarray(family.positions(kept)), "C3"),
    }


def replot(here: Path) -> None:
    """held_out.md and held_out.png again from results/held_out.json."""
    out = json.loads((here / "results" / "held_out.json").read_text())
    case = D.prepare(config.load("bridge_section_2d", out["case"]), 0.0)
    kept = D.Design(**{k: jnp.asarray(v) for k, v in out["kept"]["design"].items()})
    (here / "results" / "held_out.md").write_text(table(out))
    plot(out, shapes_of(case.family, case.default, kept), here / "held_out.png")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--lr", type=float, default=1.0, help="adam step, scaled units")
    ap.add_argument("--window", type=int, default=1100, help="training steps")
    ap.add_argument("--truncate", type=int, default=100, help="steps of memory")
    ap.add_argument("--fd-step", type=float, default=2.0, help="scaled units")
    ap.add_argument(
        "--gradient", choices=("fd", "truncated"), default="fd", help="see train()"
    )
    ap.add_argument("--horizon", type=float, default=0.13, help="held-out s")
    ap.add_argument("--fine", type=float, default=0.006, help="finer l0, m")
    ap.add_argument("--out", default=None, help="where the files go (default: here)")
    ap.add_argument(
        "--replot", action="store_true", help="table and chart from the JSON only"
    )
    ap.add_argument(
        "--smoke", action="store_true", help="two members, a few steps: a dry run"
    )
    args = ap.parse_args()
    global TRAIN_HEIGHTS, TRAIN_SEEDS, HELD_HEIGHTS, HELD_SEEDS
    if args.smoke:
        TRAIN_HEIGHTS, TRAIN_SEEDS = [0.22, 0.23], [1]
        HELD_HEIGHTS, HELD_SEEDS = [0.225, 0.235], [11]
    here = Path(args.out or ("/tmp/held_out_smoke" if args.smoke else HERE))
    if args.replot:
        replot(here)
        return
    sets = [*common.SETS, f"scene.jitter={JITTER}"]
    cfg = config.load("bridge_section_2d", sets)
    case, starts, t_pre = ensemble(cfg, TRAIN_HEIGHTS, TRAIN_SEEDS, T_START)
    print(f"training ensemble: {case.members} members, pre-run {t_pre:.0f} s")
    (here / "results").mkdir(parents=True, exist_ok=True)
    history = train(case, starts, args, here / "results")
    ok = [r for r in history if r["ok"] and r["fluid_gap_l0"] > 1.0]
    kept = min(ok, key=lambda r: r["J"])
    d0 = case.default
    designs = {
        "baseline": d0,
        "kept": D.Design(**{k: jnp.asarray(v) for k, v in kept["design"].items()}),
    }
    shapes = shapes_of(case.family, d0, designs["kept"])
    out = {
        "case": sets,
        "t_start_s": T_START,
        "train": {
            "heights_m": TRAIN_HEIGHTS,
            "seeds": TRAIN_SEEDS,
            "l0_m": cfg.numerics.l0,
            "window": args.window,
            "gradient": args.gradient,
            "fd_step_scaled": args.fd_step,
            "truncate": args.truncate if args.gradient == "truncated" else 0,
            "pre_run_s": t_pre,
            "objective": f"ensemble mean smooth peak uplift, T = {OBJ.temperature} W, raw",
        },
        "bounds_scaled": BOUNDS.tolist(),
        "levers": LEVERS,
        "lr": args.lr,
        "history": history,
        "kept": kept,
        "baseline": d0.as_dict(),
        "held_heights_m": HELD_HEIGHTS,
        "held_seeds": HELD_SEEDS,
        "horizon_s": args.horizon,
        "capacity": {"median_W": MEDIAN, "beta": BETA},
        "held_out": {},
    }
    del case, starts
    for l0 in (cfg.numerics.l0, args.fine):
        cfg_l = config.load("bridge_section_2d", [*sets, f"numerics.l0={l0}"])
        held, held_starts, t_pre = ensemble(cfg_l, HELD_HEIGHTS, HELD_SEEDS, T_START)
        print(f"held out at l0 = {l0} m: {held.members} members, pre-run {t_pre:.0f} s")
        res = evaluate(held, held_starts, designs, args.horizon)
        res["pre_run_s"] = t_pre
        res["particles_per_member"] = int(held.state.particles.x.shape[1])
        res["stats"] = {
            key: paired(res["loads"]["baseline"][key], res["loads"]["kept"][key])
            for key, _ in QUANTITIES
        }
        out["held_out"][str(l0)] = res
        del held, held_starts
    (here / "results" / "held_out.json").write_text(json.dumps(out, indent=1))
    (here / "results" / "held_out.md").write_text(table(out))
    print(table(out))
    plot(out, shapes, here / "held_out.png")


if __name__ == "__main__":
    main()
