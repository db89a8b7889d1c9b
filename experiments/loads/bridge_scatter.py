"""How much of the bridge deck's load is one realisation: the same run with
its fluid particles' start moved by a millionth of l0.

``bridge_section_2d`` held, as in ``bridge_convergence.py``, repeated with
``scene.jitter`` (each fluid particle's start shifted uniformly within
+-jitter l0, default 1e-6, ``scene.seed`` 1..M). A perturbation that small
changes nothing an engineer could control; if the members' peak loads,
overshoot impulses and failure times still spread as far apart as the
resolutions and precisions of ``bridge_convergence.py`` do, the impact is
chaotic and a single run's peak does not converge: only the ensemble's
statistics can.

    python experiments/loads/bridge_scatter.py [--l0 8] [--members 6]
        [--jitter 1e-6] [--scheme paper] [--dtype float64]
        [--variant NAME]   # a named variant of variants.py, e.g. "two-layer slab"
        [--set KEY=VALUE ... --tag NAME]   # an unnamed one, e.g. bridge.flange_width=0.003
        [--file bridge_scatter_repeat --first-seed 9]   # a second ensemble

Appends to results/bridge_scatter.json (or FILE.json); ``plot.py`` writes
the table.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import store
import variants
from bridge_convergence import one

OUT = Path(__file__).parent / "results"


def jittered(sets: tuple, jitter: float, seed: int) -> tuple[str, ...]:
    """A variant's overrides ``sets`` with the fluid start jittered by
    ``jitter`` l0 (seed ``seed``)."""
    return (*sets, f"scene.jitter={jitter}", f"scene.seed={seed}")


def member(l0_mm, dtype, scheme, jitter, seed, sets=(), tag="") -> dict:
    """One member's scalars (no histories): ``bridge_convergence.one`` with
    its fluid start jittered (``jittered``); ``sets``: the overrides of a
    variant named ``tag`` ("" for the case as it is)."""
    run = one(l0_mm, dtype, scheme, jittered(sets, jitter, seed))
    scalars = {k: v for k, v in run.items() if not isinstance(v, list)}
    return scalars | {"jitter": jitter, "seed": seed, "tag": tag}


def member_arguments(
    ap: argparse.ArgumentParser, members: int, file: str = "bridge_scatter"
) -> None:
    """The options that pick the members: l0s, how many, jitter, scheme,
    dtype, variant, and the results file (``file`` by default)."""
    ap.add_argument("--l0", type=float, nargs="+", default=[8])
    ap.add_argument("--members", type=int, default=members)
    ap.add_argument(
        "--first-seed", type=int, default=1, help="seeds first .. first + members - 1"
    )
    ap.add_argument("--jitter", type=float, default=1e-6)
    ap.add_argument("--scheme", default="paper")
    ap.add_argument("--dtype", default="float64")
    ap.add_argument("--fresh", action="store_true")
    ap.add_argument("--set", dest="sets", nargs="*", default=[], metavar="KEY=VALUE")
    ap.add_argument("--tag", default="", help="the variant's name (with --set)")
    ap.add_argument(
        "--variant",
        default="",
        metavar="NAME",
        help="a variant of variants.py: its overrides at each l0, tagged NAME",
    )
    ap.add_argument(
        "--file",
        default=file,
        help=f"results/FILE.json; {file}_repeat: a second ensemble of a case "
        "(--first-seed 9), which plot.py sets beside the first",
    )


def member_jobs(args) -> dict[str, dict]:
    """The members of ``member_arguments``' choice, keyed
    "l0|dtype|scheme|jitter|seed" (and "|tag" for a variant), seeds
    first_seed.. (1 by default), ``members`` of them: ``member``'s arguments.
    A ``--variant`` takes its overrides at each l0 from ``variants.py``."""
    if args.variant and (args.sets or args.tag):
        raise SystemExit(
            f"--variant {args.variant!r} names its overrides and tag; "
            "leave out --set and --tag, or give those two without --variant"
        )
    if args.sets and not args.tag:
        raise SystemExit("--set needs a --tag naming the variant")
    tag = args.variant or args.tag
    suffix = f"|{tag}" if tag else ""

    def sets(l0):
        return variants.overrides(tag, l0) if args.variant else tuple(args.sets)

    return {
        f"{l0:g}|{args.dtype}|{args.scheme}|{args.jitter:g}|{seed}{suffix}": {
            "l0_mm": l0,
            "dtype": args.dtype,
            "scheme": args.scheme,
            "jitter": args.jitter,
            "seed": seed,
            "sets": sets(l0),
            "tag": tag,
        }
        for l0 in args.l0
        for seed in range(args.first_seed, args.first_seed + args.members)
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    member_arguments(ap, members=6)
    args = ap.parse_args()
    store.run_all(OUT / f"{args.file}.json", member_jobs(args), member, args.fresh)


if __name__ == "__main__":
    main()
