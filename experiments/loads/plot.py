"""Tables and charts of the load studies (``lobovsky.py``,
``bridge_convergence.py``, ``bridge_scatter.py``, ``box_deck.py``) from
their results files.

    python experiments/loads/plot.py

Writes results/lobovsky.md and .png, results/lobovsky_ensemble.md and
.png, results/lobovsky_summary.md, results/bridge_convergence.md and .png,
results/bridge_scatter.md, results/box_deck.md and
results/deck_ensembles.png (whatever of the results exists).
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import lobovsky as lobovsky_case  # noqa: E402  (this folder's lobovsky.py)
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402
from store import LOADED, scheme_label, span  # noqa: E402  (this folder's store.py)

from emps_jax import analysis  # noqa: E402

OUT = Path(__file__).parent / "results"


def noise_spectrum(r: dict) -> tuple[float, float]:
    """Where the noise of a Lobovsky run lives: the frequency (Hz) of the
    largest peak of the spectrum of its 5 ms mean minus its 50 ms mean over
    tau 3-6.6, and the share of that noise's power between 20 and 120 Hz
    (the water layer's acoustic modes, c / 4D, at Ma = 0.2)."""
    tau, mean5 = np.asarray(r["tau"]), np.asarray(r["p_star_5ms"])
    dt = (tau[1] - tau[0]) / np.sqrt(9.81 / lobovsky_case.H)  # tau = t sqrt(g/H)
    slow = analysis.running_mean(mean5, max(1, round(0.05 / dt)))
    window = (tau >= 3.0) & (tau <= 6.6)
    noise = (mean5 - slow)[window]
    power = np.abs(np.fft.rfft(noise - noise.mean())) ** 2
    freq = np.fft.rfftfreq(noise.size, dt)
    band = (freq >= 20) & (freq <= 120)
    return float(freq[np.argmax(power)]), float(power[band].sum() / power.sum())


def fluid_probe(r: dict) -> str:
    """The fluid-only probe's RMS, bias and noise of a run ("" for runs
    recorded before it)."""
    f = r.get("fluid_probe")
    return f"{f['rms']:.3f}, {f['bias']:+.3f}, {f['noise']:.3f}" if f else ""


def finish_pressure_chart(fig, axes, name: str) -> None:
    """Label and bound the p*(tau) panels ``axes`` alike, save as results/NAME."""
    for ax in np.atleast_1d(axes):
        ax.set_ylabel("p*")
        ax.set_xlim(2, 7)
        ax.set_ylim(-0.2, 4)
        ax.legend(fontsize=7)
    np.atleast_1d(axes)[-1].set_xlabel("tau = t sqrt(g/H)")
    fig.tight_layout()
    fig.savefig(OUT / name, dpi=90)


def lobovsky() -> None:
    path = OUT / "lobovsky.json"
    if not path.exists():
        return
    variants = OUT / "lobovsky_variants.json"
    found = json.loads(path.read_text())
    if variants.exists():
        found |= json.loads(variants.read_text())
    every = sorted(
        found.values(),
        key=lambda r: (bool(r.get("sets")), r["res"], r["scheme"]),
    )
    runs = [r for r in every if not r.get("sets")]  # the charts: the defaults
    lines = [
        "Lobovsky et al. (2014) sensor 1, p* = p / (rho g H), tau 3-6.6, after a 5 ms "
        "running mean (`lobovsky.py`); experiment: peak 2.84 unfiltered, "
        f"{lobovsky_case.experiment_peak(0.005):.2f} after the same 5 ms mean and "
        f"{lobovsky_case.experiment_peak(0.001):.2f} after a 1 ms mean, impact tau 2.43. "
        "wall s: each run's own time, on the machine of the session that ran it "
        "(they differ; CHANGELOG.md).",
        "",
        "| H/l0 | scheme | variant | dtype | particles | RMS | bias | noise (5 ms mean) "
        "| noise (per step) | noise peak Hz | noise in 20-120 Hz | peak (5 ms) "
        "| peak (1 ms) | impact tau | fluid-only probe: RMS, bias, noise | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in every:
        variant = ", ".join(r.get("sets", [])) or "default"
        if "failed" in r:
            lines.append(
                f"| {r['res']} | {r['scheme']} | {variant} | {r['dtype']} "
                f"| failed: {r['failed'][:120]} |"
            )
            continue
        lines.append(
            f"| {r['res']} | {r['scheme']} | {variant} | {r['dtype']} | {r['particles']} "
            f"| {r['rms']:.3f} "
            f"| {r['bias']:+.3f} | {r['noise']:.3f} | {r['noise_raw']:.3f} "
            f"| {noise_spectrum(r)[0]:.0f} | {noise_spectrum(r)[1]:.0%} | {r['peak']:.2f} "
            f"| {r['peak_1ms']:.2f} | {r['impact_tau']:.3f} | {fluid_probe(r)} "
            f"| {r['wall_s']:.0f} |"
        )
    (OUT / "lobovsky.md").write_text("\n".join(lines) + "\n")
    data = analysis.load_dataset("lobovsky_2014_H300_sensor1.csv")
    schemes = sorted({r["scheme"] for r in runs})
    fig, axes = plt.subplots(
        len(schemes), 1, figsize=(8, 3.2 * len(schemes)), sharex=True
    )
    for ax, scheme in zip(np.atleast_1d(axes), schemes, strict=True):
        ax.plot(data["tau"], data["p_star"], "k-", lw=1.5, label="experiment (mean)")
        for r in runs:
            if r["scheme"] == scheme and "failed" not in r:
                ax.plot(r["tau"], r["p_star_5ms"], lw=0.8, label=f"H/l0 = {r['res']}")
        ax.set_title(f"{scheme} scheme, 5 ms running mean")
    finish_pressure_chart(fig, axes, "lobovsky.png")


def band_correlations(members: list[dict], cfg) -> np.ndarray:
    """Pairwise correlation coefficients of the members' sensor-1 fluctuation
    over tau 3-6.6, the band the noise score measures (``lobovsky.measure``:
    the 5 ms running mean minus its own 50 ms running mean): near zero
    when the members' noise is unrelated, the case in which the mean of M
    members is quieter by 1/sqrt(M). Shape (M (M - 1) / 2,)."""
    n = min(len(m["sensor1"]) for m in members)
    t = lobovsky_case.member_times(members[0], n)
    tau = t * np.sqrt(cfg.physics.g / lobovsky_case.H)
    window = (tau >= 3.0) & (tau <= 6.6)
    bands = []
    for m in members:
        y = np.asarray(m["sensor1"][:n])
        fast = lobovsky_case.running(y, t, 0.005)
        bands.append((fast - lobovsky_case.running(fast, t, 0.05))[window])
    c = np.corrcoef(np.asarray(bands))
    return c[np.triu_indices(len(members), 1)]


def standard_error(values) -> float:
    """The standard error of the mean of values (ddof 1; 0 for one value)."""
    v = np.asarray(values, float)
    return float(v.std(ddof=1) / np.sqrt(v.size)) if v.size > 1 else 0.0


def member_groups(path: Path) -> dict[tuple, list]:
    """The members of a ``lobovsky.py --members`` results file grouped by
    (res, scheme, dtype, jitter), each group in seed order."""
    groups: dict[tuple, list] = {}
    for r in json.loads(path.read_text()).values():
        if "failed" not in r:
            key = (r["res"], r["scheme"], r["dtype"], r["jitter"])
            groups.setdefault(key, []).append(r)
    for members in groups.values():
        members.sort(key=lambda m: m["seed"])
    return groups


def lobovsky_summary(
    name: str = "lobovsky_members", jitter: float = 1e-6, dtype: str = "float64"
) -> None:
    """The docs' tables of the ensembles (results/NAME.json, members
    jittered by ``jitter`` l0, run in ``dtype``), the paper scheme's first,
    then any other scheme's, in results/lobovsky_summary.md
    (``summary_of``); and where a scheme has ensembles at an H/l0 where the
    paper's has too, how its scores differ from the paper's there
    (``against_paper``)."""
    from emps_jax import config

    cfg = config.load("lobovsky_2d", [])
    by_scheme: dict = {}
    for (res, scheme, kind, spread), members in member_groups(
        OUT / f"{name}.json"
    ).items():
        if spread == jitter and kind == dtype:
            by_scheme.setdefault(scheme, {})[res] = members
    schemes = sorted(by_scheme, key=lambda s: (s != "paper", s))
    scored = {scheme: scores_of(by_scheme[scheme], cfg) for scheme in schemes}
    lines = []
    for scheme in schemes:
        lines += summary_of(
            scheme, by_scheme[scheme], *scored[scheme], name, jitter, cfg
        )
    if "paper" in by_scheme:
        for scheme in schemes[1:]:
            lines += against_paper(
                scheme,
                by_scheme["paper"],
                by_scheme[scheme],
                scored["paper"][0],
                scored[scheme][0],
                cfg,
            )
    (OUT / "lobovsky_summary.md").write_text("\n".join(lines[1:]) + "\n")


def scores_of(groups: dict, cfg) -> tuple[dict, dict]:
    """({res: each member's scores}, {res: the members' mean's scores}),
    all probes, of one scheme's ensembles {res: members}."""
    own_of = {
        res: [lobovsky_case.ensemble_scores([m], cfg) for m in members]
        for res, members in groups.items()
    }
    mean_of = {
        res: lobovsky_case.ensemble_scores(members, cfg)
        for res, members in groups.items()
    }
    return own_of, mean_of


def in_standard_errors(change: float, se_change: float) -> str:
    """|change| / se_change to one decimal; "n/a" where the standard
    error is zero (an ensemble of one member)."""
    return f"{abs(change) / se_change:.1f}" if se_change > 0 else "n/a"


def summary_of(scheme, groups, own_of, mean_of, name, jitter, cfg) -> list[str]:
    """One scheme's tables as markdown lines, starting with a blank line.

    groups: {res: members}; own_of, mean_of: {res: each member's scores},
    {res: the members' mean's scores} (``scores_of``). The first table has
    one row per H/l0 and probe: the scores of the members' mean history,
    the bias with the standard error of the members' own biases, and each
    peak as the mean's peak; the members' own peaks as mean +- standard
    error. Where the resolutions hold different numbers of members, the
    larger ensembles are also scored on their first members only, as many
    as the smallest holds. Where the scheme has two H/l0 or more, a second
    table: the bias from one H/l0 to the next finer."""
    fewest = min(len(v) for v in groups.values())
    se = standard_error
    lines = [
        "",
        f"Lobovsky et al. (2014), the {scheme} scheme's ensembles (members jittered "
        f"by {jitter:g} l0; `plot.py`, from results/{name}.json): the scores of "
        "the members' mean history (5 ms running mean, tau 3-6.6); bias (SE): "
        "SE the standard error of the members' own biases; each peak: the "
        "mean's peak; the members' own peaks as mean +- standard error.",
        "",
        "| H/l0 | probe | RMS | bias (SE) | noise | peak 5 ms | peak 1 ms "
        "| peak 0.5 ms | impact tau |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    peaks = ("peak", "peak_1ms", "peak_05ms")
    for res, members in sorted(groups.items()):
        label = f"{res} ({len(members)})"
        for probe in lobovsky_case.PROBE_NAMES:
            own = [o[probe] for o in own_of[res]]
            e = mean_of[res][probe]
            cells = [
                f"{e[k]:.2f}; {np.mean([o[k] for o in own]):.2f} ± "
                f"{se([o[k] for o in own]):.2f}"
                for k in peaks
            ]
            lines.append(
                f"| {label} | {probe} | {e['rms']:.3f} | {e['bias']:+.3f} "
                f"({se([o['bias'] for o in own]):.3f}) | {e['noise']:.3f} | "
                + " | ".join(cells)
                + f" | {e['impact_tau']:.3f} |"
            )
        if len(members) > fewest:
            e = lobovsky_case.ensemble_scores(members[:fewest], cfg)["sensor1"]
            lines.append(
                f"| {res}, mean of {fewest} | sensor1 | {e['rms']:.3f} | "
                f"{e['bias']:+.3f} | {e['noise']:.3f} | "
                + " | ".join(f"{e[k]:.2f}" for k in peaks)
                + f" | {e['impact_tau']:.3f} |"
            )
    ordered = sorted(groups)
    if len(ordered) < 2:
        return lines
    lines += [
        "",
        "The bias from one H/l0 to the next finer: the change of the mean's "
        "bias, in standard errors of the difference (from the members' own "
        "biases).",
        "",
        "| from | to | probe | change | SE of the difference | in SE |",
        "|---|---|---|---|---|---|",
    ]
    for a, b in zip(ordered, ordered[1:], strict=False):
        for probe in lobovsky_case.PROBE_NAMES:
            (b0, s0), (b1, s1) = (
                (
                    mean_of[res][probe]["bias"],
                    se([o[probe]["bias"] for o in own_of[res]]),
                )
                for res in (a, b)
            )
            se_change = np.hypot(s0, s1)
            lines.append(
                f"| {a} | {b} | {probe} | {b1 - b0:+.3f} | {se_change:.3f} | "
                f"{in_standard_errors(b1 - b0, se_change)} |"
            )
    return lines


def against_paper(
    scheme: str, paper: dict, other: dict, paper_own: dict, other_own: dict, cfg
) -> list[str]:
    """The table, as markdown lines starting with a blank line, of how
    ``scheme``'s ensembles differ from the paper scheme's at each H/l0 both
    have; [] where they share none. Each scheme is scored on its first M
    members, M the smaller ensemble's size (a mean's RMS and noise fall
    with M): the means' bias, its difference and that in standard errors
    of the difference (from the members' own biases), RMS, noise, 5 ms
    peak and impact tau.

    paper, other: {res: members}; paper_own, other_own: {res: each
    member's scores} (``scores_of``)."""
    both = sorted(set(paper) & set(other))
    if not both:
        return []
    lines = [
        "",
        f"The {scheme} scheme against the paper scheme at each H/l0, both "
        "scored on as many members (M, each scheme's first): the means' bias, "
        "the bias's difference and that in standard errors of the difference "
        "(from the members' own biases), RMS, noise, 5 ms peak and impact "
        f"tau, paper / {scheme}.",
        "",
        "| H/l0 | M | probe | bias | difference | in SE | RMS | noise "
        "| peak 5 ms | impact tau |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for res in both:
        m = min(len(paper[res]), len(other[res]))
        paper_mean, other_mean = (
            lobovsky_case.ensemble_scores(members[res][:m], cfg)
            for members in (paper, other)
        )
        for probe in lobovsky_case.PROBE_NAMES:
            se_change = np.hypot(
                *(
                    standard_error([o[probe]["bias"] for o in own[res][:m]])
                    for own in (paper_own, other_own)
                )
            )
            paper_scores, other_scores = paper_mean[probe], other_mean[probe]
            change = other_scores["bias"] - paper_scores["bias"]
            cells = [
                _pair(paper_scores, other_scores, "bias", signed=True),
                f"{change:+.3f}",
                in_standard_errors(change, se_change),
                _pair(paper_scores, other_scores, "rms"),
                _pair(paper_scores, other_scores, "noise"),
                _pair(paper_scores, other_scores, "peak", 2),
                _pair(paper_scores, other_scores, "impact_tau"),
            ]
            lines.append(f"| {res} | {m} | {probe} | " + " | ".join(cells) + " |")
    return lines


def _pair(a: dict, b: dict, key: str, digits: int = 3, signed: bool = False) -> str:
    """'a[key] / b[key]' to ``digits`` decimals (with the sign where
    ``signed``)."""
    form = f"{'+' if signed else ''}.{digits}f"
    return f"{a[key]:{form}} / {b[key]:{form}}"


def lobovsky_ensemble(
    name: str = "lobovsky_members", out: str = "lobovsky_ensemble", chart: bool = True
):
    """The jittered members of ``lobovsky.py --members`` (results/NAME.json):
    each member's scores, and those of the members' mean history (the
    counterpart of the experiment's curve, a mean over repeats), per probe
    and per number of members averaged, in results/OUT.md (and .png with
    ``chart``)."""
    path = OUT / f"{name}.json"
    if not path.exists():
        return
    from emps_jax import config

    cfg = config.load("lobovsky_2d", [])
    groups = member_groups(path)
    points = "; ".join(
        sorted(
            {
                f"H/l0 = {r['res']}: ({r['sensor'][0]:.5f}, {r['sensor'][1]:.3f}) m"
                for rs in groups.values()
                for r in rs
            }
        )
    )
    peaks = ", ".join(
        f"{lobovsky_case.experiment_peak(w):.2f} ({w * 1e3:g} ms)"
        for w in (0.005, 0.001, 0.0005)
    )
    lines = [
        "Lobovsky et al. (2014) sensor 1: ensembles of the same dam break, each "
        "member's fluid start moved by up to `jitter` l0 (`lobovsky.py --members`), "
        "probes as 0.5 ms block means; p* after a 5 ms running mean over tau 3-6.6. "
        "'members' gives each member's own scores as mean (min-max); 'mean of M' "
        "scores the members' mean history. Three readings at one point: sensor 1 "
        "(mean of fluid and wall particles within 1.5 l0), fluid (Shepard, fluid "
        "particles within 2 l0), wall (Shepard, wall particles within 2 l0). "
        f"Sensor points: {points}. "
        "Experiment: a mean of repeats, impact tau 2.43, peak 2.84 unfiltered; "
        "the peaks after the same running means as the simulated ones: "
        f"{peaks}.",
        "",
        "| H/l0 | scheme | dtype | jitter, l0 | probe | scored | RMS | bias | noise "
        "| peak (5 ms) | peak (1 ms) | peak (0.5 ms) | impact tau |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    curves, notes = [], []
    for (res, scheme, dtype, jitter), members in sorted(groups.items()):
        for probe in lobovsky_case.PROBE_NAMES:
            # each member scored from its history, as the means are
            own = [lobovsky_case.ensemble_scores([m], cfg)[probe] for m in members]

            def cell(k, own=own, fmt="{:.3f}"):
                return span([o[k] for o in own], fmt)

            lines.append(
                f"| {res} | {scheme} | {dtype} | {jitter:g} | {probe} | {len(members)} members "
                f"| {cell('rms')} | {cell('bias', fmt='{:+.3f}')} | {cell('noise')} "
                f"| {cell('peak', fmt='{:.2f}')} | {cell('peak_1ms', fmt='{:.2f}')} "
                f"| {cell('peak_05ms', fmt='{:.2f}')} | {cell('impact_tau')} |"
            )
            for m in range(2, len(members) + 1):
                e = lobovsky_case.ensemble_scores(members[:m], cfg)[probe]
                lines.append(
                    f"| {res} | {scheme} | {dtype} | {jitter:g} | {probe} | mean of {m} "
                    f"| {e['rms']:.3f} | {e['bias']:+.3f} | {e['noise']:.3f} "
                    f"| {e['peak']:.2f} | {e['peak_1ms']:.2f} | {e['peak_05ms']:.2f} "
                    f"| {e['impact_tau']:.3f} |"
                )
        curves.append((res, scheme, jitter, members))
        if len(members) > 1:
            c = band_correlations(members, cfg)
            notes.append(
                f"H/l0 = {res}, {scheme}, {dtype}, jitter {jitter:g}: the {c.size} "
                "pairwise correlations of the members' sensor-1 5-50 ms band "
                f"(tau 3-6.6) lie in [{c.min():+.2f}, {c.max():+.2f}], mean "
                f"{c.mean():+.3f}."
            )
    lines += ["", *notes] if notes else []
    # the charts: the smallest perturbation's ensembles
    smallest = min((c[2] for c in curves), default=0.0)
    curves = [c for c in curves if c[2] == smallest]
    (OUT / f"{out}.md").write_text("\n".join(lines) + "\n")
    if not curves or not chart:
        return
    data = analysis.load_dataset("lobovsky_2014_H300_sensor1.csv")
    smoothed = lobovsky_case.experiment_mean(0.005)
    fig, axes = plt.subplots(
        len(curves), 1, figsize=(8, 3.0 * len(curves)), sharex=True
    )
    for ax, (res, scheme, jitter, members) in zip(
        np.atleast_1d(axes), curves, strict=True
    ):
        n = min(len(m["sensor1"]) for m in members)
        t = lobovsky_case.member_times(members[0], n)
        tau = t * np.sqrt(cfg.physics.g / lobovsky_case.H)
        for k, m in enumerate(members):
            mean5 = lobovsky_case.running(np.asarray(m["sensor1"][:n]), t, 0.005)
            label = "sensor 1, each member" if k == 0 else None
            ax.plot(tau, mean5, color="0.75", lw=0.6, label=label)
        for probe, colour in (("sensor1", "C3"), ("wall", "C0")):
            mean = np.mean([m[probe][:n] for m in members], axis=0)
            ax.plot(
                tau,
                lobovsky_case.running(mean, t, 0.005),
                colour,
                lw=1.1,
                label=f"{probe}, mean of {len(members)}",
            )
        ax.plot(data["tau"], data["p_star"], "k-", lw=1.5, label="experiment (mean)")
        ax.plot(*smoothed, "k--", lw=0.9, label="experiment, 5 ms running mean")
        ax.set_title(
            f"H/l0 = {res}, {scheme} scheme, jitter {jitter:g} l0, 5 ms running mean"
        )
    finish_pressure_chart(fig, axes, f"{out}.png")


def bridge() -> None:
    path = OUT / "bridge_convergence.json"
    if not path.exists():
        return
    runs = sorted(
        json.loads(path.read_text()).values(),
        key=lambda r: (r["scheme"], r["dtype"], -r["l0_mm"]),
    )
    lines = [
        "Bridge section, default bore, deck held (`bridge_convergence.py`): peak uplift F_v "
        "and peak |F_h| in deck weights W, failure time of F_d = 0.5 W bearings, for the "
        "bearings' low-pass of 0 (raw), 2 and 10 ms; momentum: F of (13); surface: the "
        "surface-integrated fluid pressure minus W. wall s: each run's own time, "
        "on the machine of the session that ran it (they differ; CHANGELOG.md).",
        "",
        "| scheme | dtype | l0 mm | particles | estimate | F_v raw | F_v 2 ms | F_v 10 ms "
        "| F_h raw | F_h 2 ms | F_h 10 ms | fails at (raw, 2, 10 ms) s | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def when(s):
        return "held" if s["failed_t"] is None else f"{s['failed_t']:.3f}"

    for r in runs:
        if "failed" in r:
            lines.append(
                f"| {r['scheme']} | {r['dtype']} | {r['l0_mm']:g} | failed: {r['failed'][:120]} |"
            )
            continue
        for est in ("momentum", "surface"):
            s = r[est]
            f = [s[k] for k in ("0ms", "2ms", "10ms")]
            lines.append(
                f"| {r['scheme']} | {r['dtype']} | {r['l0_mm']:g} | {r['particles']} | {est} | "
                + " | ".join(f"{x['peak_uplift']:+.2f}" for x in f)
                + " | "
                + " | ".join(f"{x['peak_horizontal']:.2f}" for x in f)
                + f" | {', '.join(when(x) for x in f)} | {r['wall_s']:.0f} |"
            )
    lines += [
        "",
        "How far the load overshoots F_d = 0.5 W: the impulse of F_v - F_d where "
        "positive (W ms) and the longest stretch above F_d (ms), for the low-pass of "
        "0 (raw), 2 and 10 ms.",
        "",
        "| scheme | dtype | l0 mm | estimate | impulse raw | impulse 2 ms | impulse 10 ms "
        "| longest raw | longest 2 ms | longest 10 ms |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        for est in ("momentum", "surface"):
            if est not in r or "impulse_over_W_ms" not in r[est]["0ms"]:
                continue
            f = [r[est][k] for k in ("0ms", "2ms", "10ms")]
            lines.append(
                f"| {r['scheme']} | {r['dtype']} | {r['l0_mm']:g} | {est} | "
                + " | ".join(f"{x['impulse_over_W_ms']:.2f}" for x in f)
                + " | "
                + " | ".join(f"{x['longest_over_ms']:.2f}" for x in f)
                + " |"
            )
    lines += [
        "",
        "The uplift's level and its swings while the deck is loaded (t = "
        f"{LOADED[0]:g}-{LOADED[1]:g} s), from the raw history's 0.5 ms means: "
        "their mean, their standard deviation and their largest value, in W. "
        "F_d = 0.5 W: the overshoot impulse is what the swings carry above it.",
        "",
        "| scheme | dtype | l0 mm | estimate | mean F_v | std | largest |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        if "t" not in r:
            continue
        t = np.asarray(r["t"])
        loaded = (t >= LOADED[0]) & (t <= LOADED[1])
        for est, key in (("momentum", "fv_raw"), ("surface", "fv_surface")):
            fv = np.asarray(r[key])[loaded]
            lines.append(
                f"| {r['scheme']} | {r['dtype']} | {r['l0_mm']:g} | {est} "
                f"| {fv.mean():+.3f} | {fv.std():.3f} | {fv.max():+.2f} |"
            )
    (OUT / "bridge_convergence.md").write_text("\n".join(lines) + "\n")
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.6))
    for ax, est in zip(axes[:2], ("momentum", "surface"), strict=True):
        for scheme, mark in (("paper", "o-"), ("stabilised", "s--")):
            for dtype in ("float64", "float32"):
                rs = [
                    r
                    for r in runs
                    if r["scheme"] == scheme and r["dtype"] == dtype and est in r
                ]
                if not rs:
                    continue
                l0 = [r["l0_mm"] for r in rs]
                for key, alpha in (("0ms", 1.0), ("2ms", 0.5)):
                    ax.plot(
                        l0,
                        [r[est][key]["peak_uplift"] for r in rs],
                        mark,
                        alpha=alpha,
                        label=f"{scheme} {dtype} {key}",
                    )
        ax.set_xlabel("l0, mm")
        ax.set_ylabel("peak F_v, W")
        ax.set_title(est)
        ax.invert_xaxis()
        ax.legend(fontsize=6)
    ax = axes[2]
    for scheme, mark in (("paper", "o-"), ("stabilised", "s--")):
        for dtype in ("float64", "float32"):
            rs = [
                r
                for r in runs
                if r["scheme"] == scheme
                and r["dtype"] == dtype
                and "impulse_over_W_ms" in r.get("momentum", {}).get("0ms", {})
            ]
            if rs:
                ax.plot(
                    [r["l0_mm"] for r in rs],
                    [r["momentum"]["0ms"]["impulse_over_W_ms"] for r in rs],
                    mark,
                    label=f"{scheme} {dtype}",
                )
    ax.set_xlabel("l0, mm")
    ax.set_ylabel("impulse of F_v - F_d > 0, W ms")
    ax.set_title("momentum, raw: overshoot of F_d")
    ax.invert_xaxis()
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(OUT / "bridge_convergence.png", dpi=90)


SCATTER_CAPTION = (
    "Bridge section, deck held, the same run with its fluid start jittered "
    "(`bridge_scatter.py`, seeds 1..M)"
)
BOX_CAPTION = (
    "The box deck of `box_deck.py` (192 x 48 mm, solid, the same body at every "
    "l0), held, in the bore of the bridge section with lattice-exact water "
    "depths; seeds 1..M of a 1e-6 l0 jitter"
)


def scatter(name: str = "bridge_scatter", caption: str = SCATTER_CAPTION) -> None:
    """The tables of ``bridge_scatter.py`` (or of ``box_deck.py``, whose
    members have the same form) from results/NAME.json to NAME.md: the
    members' spread, for both estimates of the load, how far each member's
    verdict hangs on the bearings' low-pass, and how the mean moves with l0
    and precision."""
    path = OUT / f"{name}.json"
    if not path.exists():
        return
    runs = [r for r in json.loads(path.read_text()).values() if "failed" not in r]
    runs += repeated(OUT / f"{name}_repeat.json")
    groups: dict = {}
    for r in runs:
        key = (scheme_label(r), r["dtype"], r["l0_mm"], r["jitter"])
        groups.setdefault(key, []).append(r)
    lines = [
        f"{caption}: mean ± standard deviation over the "
        "members (se: its standard error; min-max in brackets) of the load in W, "
        "momentum: the momentum exchange of (13); surface: the surface-integrated "
        "fluid pressure minus W; failure time of F_d = 0.5 W bearings in s.",
        "",
        "| scheme | dtype | l0 mm | jitter l0 | members | estimate | low-pass | "
        "peak F_v | peak abs(F_h) | impulse over F_d, W ms | longest over F_d, ms "
        "| fails at, s | held |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def spread(values):
        v = np.asarray(values, float)
        if v.size == 0:
            return "-"
        sd = v.std(ddof=1) if v.size > 1 else 0.0
        se = standard_error(v)
        return f"{v.mean():.2f} ± {sd:.2f} (se {se:.2f}) [{v.min():.2f}-{v.max():.2f}]"

    filters = ("0ms", "2ms", "10ms")
    verdicts = [
        "",
        "Does a member's verdict hang on the low-pass? Per member, the failure "
        "time of the raw load and the 2 ms one (2 ms less raw, ms: mean "
        "(min-max), over the members where both fail); 'same': the members "
        "whose verdict is the same at 0, 2 and 10 ms and, where they fail, "
        "whose failure times lie within ±5 ms of the raw one; 'raw and 2 ms the "
        "same': as 'same', for those two alone.",
        "",
        "| scheme | dtype | l0 mm | members | estimate | fail raw / 2 / 10 ms "
        "| 2 ms less raw, ms | raw and 2 ms the same | same |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (scheme, dtype, l0, jitter), rs in sorted(groups.items()):
        for estimate in ("momentum", "surface"):
            for key in filters:
                s = [r[estimate][key] for r in rs]
                fails = [x["failed_t"] for x in s if x["failed_t"] is not None]
                lines.append(
                    f"| {scheme} | {dtype} | {l0:g} | {jitter:g} | {len(rs)} | "
                    f"{estimate} | {key} | "
                    f"{spread([x['peak_uplift'] for x in s])} | "
                    f"{spread([x['peak_horizontal'] for x in s])} | "
                    f"{spread([x['impulse_over_W_ms'] for x in s])} | "
                    f"{spread([x['longest_over_ms'] for x in s])} | "
                    f"{spread(fails)} | {len(s) - len(fails)} |"
                )
            times = [[r[estimate][k]["failed_t"] for k in filters] for r in rs]
            counts = " / ".join(
                str(sum(t[i] is not None for t in times)) for i in range(3)
            )
            gaps = [1e3 * (t[1] - t[0]) for t in times if None not in t[:2]]
            gap = span(gaps, "{:.0f}") if gaps else "-"
            pair = sum(
                (t[0] is None and t[1] is None)
                or (None not in t[:2] and abs(t[1] - t[0]) <= 0.005)
                for t in times
            )
            same = sum(
                all(x is None for x in t)
                or (None not in t and max(abs(x - t[0]) for x in t) <= 0.005)
                for t in times
            )
            verdicts.append(
                f"| {scheme} | {dtype} | {l0:g} | {len(rs)} | {estimate} | "
                f"{counts} | {gap} | {pair} of {len(rs)} | {same} of {len(rs)} |"
            )
    lines += verdicts + changes(groups) + calibration(groups)
    (OUT / f"{name}.md").write_text("\n".join(lines) + "\n")


# the tag of ``repeated``'s members, which ``calibration`` and ``changes`` look for
SECOND_ENSEMBLE = "second ensemble"


def repeated(path: Path) -> list[dict]:
    """The members of a second ensemble of a case (``box_deck.py`` or
    ``bridge_scatter.py`` with ``--file NAME_repeat --first-seed 9``), tagged
    "second ensemble, seeds a-b" so that ``changes`` and ``calibration`` set
    them against the first: what two ensembles of one case differ by, in
    their own standard errors."""
    if not path.exists():
        return []
    runs = [r for r in json.loads(path.read_text()).values() if "failed" not in r]
    seeds = [r["seed"] for r in runs]
    tag = f"{SECOND_ENSEMBLE}, seeds {min(seeds)}-{max(seeds)}"
    return [dict(r, tag=tag) for r in runs]


VARIANTS_LABEL = "diamonds: the tagged variants of %s.md"


def ensembles_chart() -> None:
    """results/deck_ensembles.png: the members' mean peak loads (± one
    standard error) against l0, the I-girder section of ``bridge_scatter.py``
    above, the box deck of ``box_deck.py`` below; uplift by both estimates
    at each low-pass, and the 2 and 10 ms horizontal force. Variants
    (``--tag``) are single markers."""
    rows = [
        (name, title, json.loads((OUT / f"{name}.json").read_text()))
        for name, title in (
            ("bridge_scatter", "I-girder section (as built, changes with l0)"),
            ("box_deck", "box deck (the same body at every l0)"),
        )
        if (OUT / f"{name}.json").exists()
    ]
    if not rows:
        return
    fig, axes = plt.subplots(len(rows), 3, figsize=(14, 3.4 * len(rows)), squeeze=False)
    panels = (
        ("momentum", "peak_uplift", "peak F_v, W (momentum exchange)"),
        ("surface", "peak_uplift", "peak F_v, W (surface pressure)"),
        ("momentum", "peak_horizontal", "peak |F_h|, W (momentum exchange)"),
    )
    for ax_row, (name, title, done) in zip(axes, rows, strict=True):
        groups: dict = {}
        for r in done.values():
            if "failed" not in r and r["scheme"] == "paper":
                groups.setdefault((r.get("tag", ""), r["dtype"]), []).append(r)
        for ax, (estimate, q, ylabel) in zip(ax_row, panels, strict=True):
            filters = (
                ("2ms", "10ms") if q == "peak_horizontal" else ("0ms", "2ms", "10ms")
            )
            largest = 0.0
            variants_named = False
            for k, low_pass in enumerate(filters):
                for (tag, dtype), rs in sorted(groups.items()):
                    by_l0: dict = {}
                    for r in rs:
                        by_l0.setdefault(r["l0_mm"], []).append(
                            r[estimate][low_pass][q]
                        )
                    l0 = sorted(by_l0)
                    mean = [np.mean(by_l0[x]) for x in l0]
                    se = [standard_error(by_l0[x]) for x in l0]
                    largest = max(largest, *np.abs(mean))
                    style = "D" if tag else ("o-" if dtype == "float64" else "s--")
                    label = f"{low_pass} {dtype}"
                    if tag:  # one legend entry for all the variants' markers
                        label = None if variants_named else VARIANTS_LABEL % name
                        variants_named = True
                    ax.errorbar(
                        l0,
                        mean,
                        se,
                        fmt=style,
                        color=f"C{k}",
                        ms=4,
                        capsize=2,
                        alpha=1.0 if dtype == "float64" else 0.6,
                        label=label,
                    )
            ax.axhline(0.5 if q == "peak_uplift" else 0.0, color="0.6", lw=0.6)
            ax.set_xlabel("l0, mm")
            ax.set_ylabel(ylabel)
            if largest > 8:
                ax.set_yscale("symlog", linthresh=1.0)  # raw spikes beside filtered
            ax.invert_xaxis()
            ax.set_title(title, fontsize=9)
            ax.legend(fontsize=5)
    fig.tight_layout()
    fig.savefig(OUT / "deck_ensembles.png", dpi=80)
    plt.close(fig)


# Pairs of the I-girder section that build their slab in the same number of
# layers at two l0 (the case builds one layer at 4-8 mm, two at 3 mm):
# (label, the coarser run's key, the finer one's), keys as ``changes`` has them
TWO_LAYERS = "paper, two-layer slab"
SAME_LAYERS = (
    *(
        (
            f"{a:g} to {b:g} mm, both with a two-layer slab, {dtype}",
            (TWO_LAYERS, dtype, a),
            (TWO_LAYERS, dtype, b),
        )
        for dtype in ("float64", "float32")
        for a, b in ((8.0, 6.0), (6.0, 4.0))
    ),
    *(
        (
            f"{l0:g} mm with a two-layer slab, float32 against float64",
            (TWO_LAYERS, "float64", l0),
            (TWO_LAYERS, "float32", l0),
        )
        for l0 in (8.0, 6.0, 4.0)
    ),
    (
        "4 mm with a two-layer slab to 3 mm as built (two layers), float32",
        (TWO_LAYERS, "float32", 4.0),
        ("float32", 3.0),
    ),
    (
        "4 mm as built (one layer) to 3 mm with a one-layer slab, float32",
        ("float32", 4.0),
        ("paper, one-layer slab, flanges as wide as the webs", "float32", 3.0),
    ),
)

# The position-precision variants of box_deck.py's and bridge_scatter.py's
# tagged members against the plain precisions: float32 against float64 runs
# that round their positions to float32 (numerics.round_positions), then
# float64 against float32 runs that keep theirs in float64
# (numerics.positions)
ROUNDED = "paper, positions rounded to float32"
MIXED = "paper, positions in float64"
PRECISION_PAIRS = tuple(
    (
        f"{l0:g} mm, float32 against float64 with float32's positions",
        (ROUNDED, "float64", l0),
        ("float32", l0),
    )
    for l0 in (8.0, 6.0, 4.0, 3.0)
) + tuple(
    (
        f"{l0:g} mm, float64 against float32 with float64 positions",
        ("float64", l0),
        (MIXED, "float32", l0),
    )
    for l0 in (8.0, 6.0, 4.0, 3.0)
)


# The measures of the change tables: (column, low-pass, member key)
CHANGE_MEASURES = (
    ("raw peak, W", "0ms", "peak_uplift"),
    ("2 ms peak, W", "2ms", "peak_uplift"),
    ("raw impulse, W ms", "0ms", "impulse_over_W_ms"),
    ("2 ms peak abs(F_h), W", "2ms", "peak_horizontal"),
    ("10 ms peak abs(F_h), W", "10ms", "peak_horizontal"),
)


def difference(first: list, second: list, estimate: str, low_pass: str, q: str):
    """(mean of first, mean of second, standard error of their difference)
    of one measure over two groups of members."""
    a, b = ([r[estimate][low_pass][q] for r in rs] for rs in (first, second))
    return (
        float(np.mean(a)),
        float(np.mean(b)),
        float(np.hypot(*map(standard_error, (a, b)))),
    )


def chance(pairs: list) -> dict | None:
    """How the |difference| / SE of pairs of ensembles of one case falls
    over the measures of the change table, beside Student's t for
    independent members with normal means (n1 + n2 - 2 degrees of freedom).
    pairs: (first members, second members). None without pairs."""
    z, dof = [], []
    for first, second in pairs:
        for estimate in ("momentum", "surface"):
            for _, low_pass, q in CHANGE_MEASURES:
                m1, m2, se = difference(first, second, estimate, low_pass, q)
                z.append(abs(m2 - m1) / se)
                dof.append(len(first) + len(second) - 2)
    if not z:
        return None
    z, dof = np.array(z), np.array(dof)
    return {
        "count": len(z),
        "median": float(np.median(z)),
        "largest": float(z.max()),
        "above": {k: int(np.sum(z > k)) for k in (2, 3)},
        "expected": {k: float(np.sum(2 * stats.t.sf(k, dof))) for k in (2, 3)},
        "dof": "-".join(sorted({str(d) for d in dof})),
    }


def chance_line(what: str, cases: dict, c: dict) -> list[str]:
    """The line under a members' table that sums up ``chance``'s ``c`` for
    ``what`` (which pairs), at the l0s of ``cases`` (dtype -> l0 labels)."""
    return [
        "",
        f"{what}, "
        + " and ".join(f"{d} at l0 = {', '.join(ls)} mm" for d, ls in cases.items())
        + ": "
        f"{c['count']} differences (two estimates, the five measures above), "
        f"|difference| / SE median {c['median']:.1f}, largest {c['largest']:.1f}; "
        f"{c['above'][2]} above 2 SE and {c['above'][3]} above 3. For "
        "independent members with normal means (Student's t, "
        f"{c['dof']} degrees of freedom) about "
        f"{c['expected'][2]:.1f} would be above 2 and {c['expected'][3]:.1f} above "
        "3; the measures of one member are not independent of each other.",
    ]


def calibration(groups: dict) -> list[str]:
    """Lines that sum up every second ensemble (``repeated``) against its
    first (``chance``), one line for each scheme (the paper scheme's
    first), and the first half of the seeds of every eight-member ensemble
    against its second half (``halves``)."""
    by_scheme: dict = {}
    for (scheme, dtype, l0, jitter), second in sorted(groups.items(), reverse=True):
        base = scheme.split(f", {SECOND_ENSEMBLE}")[0]
        first = groups.get((base, dtype, l0, jitter))
        if SECOND_ENSEMBLE not in scheme or first is None:
            continue
        pairs, cases = by_scheme.setdefault(base, ([], {}))
        cases.setdefault(dtype, []).append(f"{l0:g}")
        pairs.append((first, second))
    out = []
    for base in sorted(by_scheme, key=lambda b: (b != "paper", b)):
        pairs, cases = by_scheme[base]
        what = "The second ensembles against the first"
        if base != "paper":
            what = f"The {base} scheme's second ensembles against its first"
        if c := chance(pairs):
            out += chance_line(what, cases, c)
    return out + halves(groups)


# the ensembles that ``halves`` splits: the case and float64 positions
HALVED = ("paper", MIXED)


def halves(groups: dict, members: int = 8) -> list[str]:
    """The line that sets seeds 1-4 of every ``members``-member ensemble
    of ``HALVED`` against seeds 5-8 (``chance``): two ensembles of one
    case from members already run, on any deck."""
    pairs, cases, half = [], {}, members // 2
    for (scheme, dtype, l0, _), rs in sorted(groups.items(), reverse=True):
        seeds = sorted(r["seed"] for r in rs)
        if scheme not in HALVED or seeds != list(range(1, members + 1)):
            continue
        label = dtype if scheme == "paper" else f"{dtype} with {scheme[7:]}"
        cases.setdefault(label, []).append(f"{l0:g}")
        first = [r for r in rs if r["seed"] <= half]
        pairs.append((first, [r for r in rs if r["seed"] > half]))
    c = chance(pairs)
    if c is None:
        return []
    what = f"Seeds 1-{half} against {half + 1}-{members} of each {members}-member"
    return chance_line(f"{what} ensemble", cases, c)


def changes(groups: dict) -> list[str]:
    """Table lines: how the members' mean moves from one l0 to the next finer
    (in each precision) and from float64 to float32 at each l0, for the
    paper scheme and both estimates, in % and in standard errors of the
    difference."""
    paper = {
        (dtype, float(l0)): rs
        for (scheme, dtype, l0, _), rs in groups.items()
        if scheme == "paper"
    }
    variants = {
        (scheme, dtype, float(l0)): rs
        for (scheme, dtype, l0, _), rs in groups.items()
        if scheme.startswith("paper, ")
    }
    sizes = sorted({l0 for _, l0 in paper}, reverse=True)
    runs = paper | variants

    def change(a, b, estimate, low_pass, q):
        if a not in runs or b not in runs:
            return "-"
        m1, m2, se = difference(runs[a], runs[b], estimate, low_pass, q)
        return (
            f"{m2 - m1:+.2f}, {100 * (m2 / m1 - 1):+.0f} % ({abs(m2 - m1) / se:.1f} SE)"
        )

    steps = (
        [
            (f"{a:g} to {b:g} mm, {dtype}", (dtype, a), (dtype, b))
            for dtype in ("float64", "float32")
            for a, b in zip(sizes, sizes[1:], strict=False)
        ]
        + [
            (f"{l0:g} mm, float32 against float64", ("float64", l0), ("float32", l0))
            for l0 in sizes
        ]
        + [
            (f"{l0:g} mm, {dtype}: the case against {scheme[7:]}", (dtype, l0), key)
            for key in sorted(variants)
            for scheme, dtype, l0 in [key]
        ]
        + [
            (label, a, b)
            for label, a, b in SAME_LAYERS + PRECISION_PAIRS
            if a in runs and b in runs
        ]
        + [  # float32 against float64 within the second ensembles too
            (f"{l0:g} mm, float32 against float64, {scheme[7:]}", a, b)
            for scheme in sorted({k[0] for k in variants if SECOND_ENSEMBLE in k[0]})
            for l0 in sizes
            for a, b in [((scheme, "float64", l0), (scheme, "float32", l0))]
            if a in runs and b in runs
        ]
    )
    out = [
        "",
        "How the members' mean moves (paper scheme): from one l0 to the next "
        "finer in each precision, from float64 to float32, and from the case "
        "to each variant: the difference, in % and in standard errors of the "
        "difference ('-': a run not made).",
        "",
        "| change | estimate | " + " | ".join(q[0] for q in CHANGE_MEASURES) + " |",
        "|---|---|" + "---|" * len(CHANGE_MEASURES),
    ]
    for label, a, b in steps:
        for estimate in ("momentum", "surface"):
            cells = [change(a, b, estimate, lp, q) for _, lp, q in CHANGE_MEASURES]
            out.append(f"| {label} | {estimate} | " + " | ".join(cells) + " |")
    return out


if __name__ == "__main__":
    lobovsky()
    lobovsky_ensemble()
    lobovsky_summary()
    # the same ensembles with the sensors at the experiment's x = 1.61 m,
    # off the face as built (lobovsky.on_the_face)
    lobovsky_ensemble("lobovsky_members_at_1.61", "lobovsky_ensemble_at_1.61", False)
    bridge()
    scatter()
    scatter("box_deck", BOX_CAPTION)
    ensembles_chart()
