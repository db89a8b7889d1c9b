"""Does averaging over an ensemble make the design objective smooth?

The small bridge section of ``common.py`` (l0 = 8 mm), with an ensemble of
16 starts: 4 reservoir heights h0 x 4 seeds of a jitter of the fluid's start
(uniform +-0.05 l0, ``scene.jitter``), pre-run together with the deck held
(``design.prepare_ensemble``) to just before the tallest member's bore reaches
the deck, then 1000 held-deck steps per design as one ``vmap``ped batch.

The lever: girder depth at a fixed road level (a deeper girder hangs lower,
as in ``optimise.py``), scanned over +-5 mm in 1 mm steps. For each design
every member's objectives are kept, so that the scan of the mean over 1, 4
and 16 members comes from the same runs (16 single members, 4 disjoint
groups of 4 (one member of each height), all 16). Roughness of a scan: the
RMS of its residual from the least-squares quadratic in the depth.

Gradient check of the 16-member mean (float64): reverse mode of the smooth
peak (and forward mode along the lever for every objective) against central
differences at h = 0.1, 0.3 and 1 mm.

    python experiments/design/ensemble.py [--steps 1000] [--seeds 4]
    python experiments/design/ensemble.py --set numerics.scheme=stabilised \
        --name ensemble_stabilised --no-gradient     # the scan of a variant

Writes results/NAME.json, results/NAME.md and NAME.png here (NAME:
ensemble by default).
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

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from emps_jax import config  # noqa: E402
from emps_jax import design as D  # noqa: E402

HERE = Path(__file__).parent
HEIGHTS = [0.20, 0.21, 0.22, 0.23]  # m
JITTER = 0.05  # l0
T_START = 0.135  # s: the tallest member's bore about 2 l0 from the deck
SCAN = np.arange(-5, 6) * 1e-3  # m of girder depth
STEPS_H = [1e-4, 3e-4, 1e-3]  # m
OBJECTIVES = ("smooth_peak_uplift", "uplift_impulse", "quasi_steady_uplift")
OBJ = D.Objective(temperature=0.2)


def lever(case):
    """design(dz): girder depth + dz with the road level held; the unit
    direction of the lever as a ``Design``."""
    d0 = case.default

    def design(dz):
        return d0.replace(
            girder_depth=d0.girder_depth + dz, clearance=d0.clearance - dz
        )

    direction = D.Design(
        girder_depth=jnp.asarray(1.0),
        clearance=jnp.asarray(-1.0),
        overhang=jnp.asarray(0.0),
    )
    return design, direction


def roughness(dz, j):
    """RMS residual of j (n,) from its least-squares quadratic in dz, and
    that quadratic's slope at dz = 0."""
    coef = np.polyfit(dz, j, 2)
    return float(np.sqrt(np.mean((j - np.polyval(coef, dz)) ** 2))), float(coef[1])


def groups(n_heights, n_seeds):
    """Member indices (height-major) of: each single member; disjoint groups
    with one member of every height; everything."""
    rows = np.arange(n_heights * n_seeds).reshape(n_heights, n_seeds)
    return {
        1: [[int(r)] for r in rows.ravel()],
        n_heights: [rows[:, s].tolist() for s in range(n_seeds)],
        n_heights * n_seeds: [rows.ravel().tolist()],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--chunk", type=int, default=25)
    ap.add_argument("--seeds", type=int, default=4, help="jitter seeds per height")
    ap.add_argument("--set", action="append", default=[], help="a config override")
    ap.add_argument("--name", default="ensemble", help="stem of the output files")
    ap.add_argument("--no-gradient", action="store_true", help="the scan only")
    args = ap.parse_args()
    seeds = list(range(1, args.seeds + 1))
    heights = [h for h in HEIGHTS for _ in seeds]
    sets = [*common.SETS, f"scene.jitter={JITTER}", *args.set]
    cfg = config.load("bridge_section_2d", sets)
    t0 = time.perf_counter()
    case = D.prepare_ensemble(cfg, heights, seeds * len(HEIGHTS), t_start=T_START)
    t_pre = time.perf_counter() - t0
    design, direction = lever(case)
    starts = [case.member(b).state for b in range(case.members)]
    gaps = [
        case.family.fluid_gap(design(dz), state)
        for state in starts
        for dz in (SCAN[0], SCAN[-1])
    ]
    print(
        f"pre-run {t_pre:.0f} s; smallest deck-fluid gap at the start {min(gaps):.2f} l0"
    )
    if min(gaps) < 1.0:
        raise SystemExit(
            f"a scanned deck overlaps the fluid at t = {T_START} s (gap {min(gaps):.2f} l0): "
            "start earlier (T_START)"
        )
    setup = D.Setup.of(case, args.steps, args.chunk)
    fwd = D.forward(setup, OBJ)

    def members(dz):
        _, aux = fwd(design(dz), *case.start)
        if bool(aux["overflow"]) or np.any(np.asarray(aux["error"])):
            raise RuntimeError(f"dz = {dz}: overflow or error flags {aux['error']}")
        return {k: np.asarray(aux[k]).tolist() for k in OBJECTIVES}

    t0 = time.perf_counter()
    scan = [members(float(dz)) for dz in SCAN]
    t_scan = time.perf_counter() - t0
    print(f"scan of {len(SCAN)} designs x {case.members} members: {t_scan:.0f} s")
    extra = {
        h: (members(h), members(-h))
        for h in STEPS_H
        if h not in SCAN and not args.no_gradient
    }
    at = {float(dz): r for dz, r in zip(SCAN, scan, strict=True)}

    def value(r, name):
        return float(np.mean(r[name]))

    def fd(name, h):
        plus, minus = (at[h], at[-h]) if h in at else extra[h]
        return (value(plus, name) - value(minus, name)) / (2 * h)

    out = {
        "case": sets,
        "heights_m": HEIGHTS,
        "seeds": seeds,
        "t_start_s": T_START,
        "steps": args.steps,
        "dt_s": float(np.asarray(case.params.dt)[0]),
        "particles_per_member": int(case.state.particles.x.shape[1]),
        "smallest_start_gap_l0": min(gaps),
        "lever": "girder depth + dz, clearance - dz (road level held)",
        "scan_dz_m": SCAN.tolist(),
        "scan": scan,
        "timing_s": {"pre_run": t_pre, "scan": t_scan},
        "roughness": {},
    }
    for name in OBJECTIVES:
        out["roughness"][name] = roughness_by_size(scan, name, len(seeds))
    if not args.no_gradient:
        out["gradient"] = gradients(case, setup, design, direction, fd)
        v_rev = out["gradient"].pop("value")
        assert abs(v_rev - value(at[0.0], OBJECTIVES[0])) < 1e-9 * abs(v_rev) + 1e-12
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / f"{args.name}.json").write_text(json.dumps(out, indent=1))
    (HERE / "results" / f"{args.name}.md").write_text(table(out))
    print(table(out))
    plot(out, HERE / f"{args.name}.png")


def roughness_by_size(scan, name, n_seeds):
    """{members: {median_rms, groups}} of the scans of the ensemble means."""
    rough = {}
    for n, sets in groups(len(HEIGHTS), n_seeds).items():
        rows = []
        for members_ in sets:
            j = np.asarray([np.mean(np.asarray(r[name])[members_]) for r in scan])
            rms, slope = roughness(SCAN, j)
            rows.append(
                {"members": members_, "rms": rms, "slope": slope, "J": j.tolist()}
            )
        rough[n] = {
            "median_rms": float(np.median([r["rms"] for r in rows])),
            "groups": rows,
        }
    return rough


def gradients(case, setup, design, direction, fd) -> dict:
    """Forward mode along the lever (every objective at once) and reverse
    mode of the smooth peak, against the central differences fd(name, h)."""

    def means(d):
        _, aux = D.objective(d, *case.start, setup, OBJ)
        return jnp.stack([aux["ensemble_mean"][k] for k in OBJECTIVES])

    t0 = time.perf_counter()
    _, tangent = jax.block_until_ready(
        jax.jit(lambda d, v: jax.jvp(means, (d,), (v,)))(design(0.0), direction)
    )
    t_jvp = time.perf_counter() - t0
    t0 = time.perf_counter()
    (v_rev, _), grad = jax.block_until_ready(
        D.value_and_grad(setup, OBJ)(design(0.0), *case.start)
    )
    t_rev = time.perf_counter() - t0
    rev_along = sum(
        float(getattr(grad, k)) * float(getattr(direction, k)) for k in D.FIELDS
    )
    out = {
        "value": float(v_rev),
        "timing_s": {"jvp_compile_and_run": t_jvp, "reverse_compile_and_run": t_rev},
        "reverse_smooth_peak_along_lever": rev_along,
        "reverse_grad": {k: float(getattr(grad, k)) for k in D.FIELDS},
    }
    for i, name in enumerate(OBJECTIVES):
        ad = float(tangent[i])
        out[name] = {
            "jvp_along_lever": ad,
            "fd": [
                {
                    "h_m": h,
                    "fd": fd(name, h),
                    "rel_error": abs(fd(name, h) - ad) / abs(ad)
                    if ad
                    else float("inf"),
                }
                for h in STEPS_H
            ],
        }
    return out


def table(out: dict) -> str:
    lines = [
        "# Ensemble objectives: roughness and gradient check",
        "",
        f"`python experiments/design/ensemble.py` ({out['steps']} steps from "
        f"t = {out['t_start_s']} s, {out['particles_per_member']} particles per member, "
        f"h0 = {out['heights_m']} m x seeds {out['seeds']}, jitter "
        f"{JITTER} l0; lever: {out['lever']}; float64; settings beyond common.py: "
        f"{', '.join(out['case'][len(common.SETS) :])}).",
        "",
        "Roughness: RMS residual of the scan (+-5 mm, 1 mm steps) from its "
        "least-squares quadratic, median over the groups of that size.",
        "",
    ]
    sizes = sorted(next(iter(out["roughness"].values())), key=int)
    lines += [
        "| objective | unit | " + " | ".join(f"{n} members" for n in sizes) + " |",
        "|---|---|" + "---|" * len(sizes),
    ]
    units = {
        "smooth_peak_uplift": "N/m",
        "uplift_impulse": "N s/m",
        "quasi_steady_uplift": "N/m",
    }
    for name, rough in out["roughness"].items():
        cells = [f"{rough[n]['median_rms']:.4g}" for n in sorted(rough, key=int)]
        lines.append(f"| {name} | {units[name]} | " + " | ".join(cells) + " |")
    if "gradient" not in out:
        lines += ["", f"Times (2 CPU cores, compile included): {times(out)}.", ""]
        return "\n".join(lines)
    lines += [
        "",
        f"Gradient of the {sizes[-1]}-member mean along the lever (forward mode) against "
        "central differences:",
        "",
        "| objective | AD | FD h = 0.1 mm | 0.3 mm | 1 mm |",
        "|---|---|---|---|---|",
    ]
    for name in OBJECTIVES:
        g = out["gradient"][name]
        cells = [f"{r['fd']:.4g} ({100 * r['rel_error']:.1f} %)" for r in g["fd"]]
        lines.append(
            f"| {name} | {g['jvp_along_lever']:.4g} | " + " | ".join(cells) + " |"
        )
    rev = out["gradient"]["reverse_smooth_peak_along_lever"]
    lines += [
        "",
        f"Reverse mode of the smooth peak along the lever: {rev:.6g} "
        f"(forward mode {out['gradient']['smooth_peak_uplift']['jvp_along_lever']:.6g}).",
        "",
        f"Times (2 CPU cores, compile included): {times(out)}.",
        "",
    ]
    return "\n".join(lines)


def times(out: dict) -> str:
    t = {**out["timing_s"], **out.get("gradient", {}).get("timing_s", {})}
    return ", ".join(f"{k} {v:.0f} s" for k, v in t.items())


def plot(out: dict, path: Path) -> None:
    dz = np.asarray(out["scan_dz_m"]) * 1e3
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    for ax, name in zip(axes, OBJECTIVES, strict=True):
        rough = out["roughness"][name]
        for n, style, alpha in (("1", "-", 0.25), ("4", "-", 0.7), ("16", "o-", 1.0)):
            for k, g in enumerate(
                rough.get(n, rough.get(int(n), {})).get("groups", [])
            ):
                ax.plot(
                    dz,
                    g["J"],
                    style,
                    color={"1": "0.5", "4": "C0", "16": "C3"}[n],
                    alpha=alpha,
                    lw=2 if n == "16" else 1,
                    label=f"{n} member{'s' if n != '1' else ''}" if k == 0 else None,
                )
        ax.set_xlabel("girder depth change at fixed road level, mm")
        ax.set_title(name)
        ax.legend(fontsize=8)
    fig.suptitle(
        f"ensemble means over a +-5 mm scan, {out['steps']} steps from t = {out['t_start_s']} s"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)


if __name__ == "__main__":
    main()
