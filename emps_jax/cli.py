"""The ``emps`` command: run a case, list the built-in cases, make surfaces
and pictures of a run file."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from . import commands, config
from .config import tomllib


def _run(args) -> int:
    import jax

    from . import bearings, io, plots
    from .rollout import Simulation, SimulationError

    if args.restart:
        text = io.read_config_text(args.restart)
        data = tomllib.loads(text)
        for item in args.set:
            section, key, value = config.parse_override(item)
            data.setdefault(section, {})[key] = value
        cfg = config.from_dict(data, name=data.pop("name", "restart"))
        out_dir = Path(args.restart).parent
    else:
        cfg = config.load(args.case, args.set)
        out_dir = Path(args.out or cfg.output.dir)
    sim = Simulation.from_config(cfg)
    path = out_dir / "run.h5"
    if args.restart:
        with io.open_run(args.restart) as f:
            g = f["frames"]
            if g["t"].shape[0] == 0:
                raise io.RunFileError(f"{args.restart} has no frame to restart from")
            if not np.array_equal(f["particles/tag"][:], sim.particles.tag):
                raise io.RunFileError(
                    f"{args.restart}: its particles do not match its configuration"
                )
            last = {k: g[k][-1] for k in ("x", "v", "p", "n")}
            if "bodies" in f:
                b = f["bodies"]
                names = ("x", "q", "v", "omega", io.LOAD_FIELD, *io.PER_BODY_FIELDS)
                last.update({f"body_{k}": b[k][-1] for k in names})
                last["body_failed_step"] = b["failed_step"][:]
            step = int(g["step"][-1])
        sim.restore(last, step)
        writer = io.RunWriter.append(args.restart)
        path = Path(args.restart)
    else:
        writer = io.RunWriter.create(
            path,
            cfg,
            sim.particles.tag,
            sim.params.dt,
            sim.save_every,
            cfg.numerics.dtype,
            sim.state.bodies,
            sim.particles.densities,
        )
    p = sim.params
    counts = ", ".join(f"{v} {k}" for k, v in sim.particles.counts.items())
    print(
        f"emps: {cfg.name}: {sim.n_particles} particles ({counts}), {p.dim}D, l0 = {p.l0:g} m, "
        f"dt = {p.dt:.3g} s (c dt/l0 = {p.courant:.2f}), c = {p.c:.3g} m/s, "
        f"{sim.n_frames - sim.frame_index} frames of {sim.save_every} steps, {cfg.numerics.dtype}, "
        f"{jax.default_backend()}"
    )
    try:
        stats = sim.run(on_frames=writer.write, progress=not args.quiet)
    except SimulationError as e:
        writer.close()
        commands.after_run(path)
        print(
            f"emps: error: {e}\nemps: frames up to the error are kept in {path}",
            file=sys.stderr,
        )
        return 3
    writer.close()
    commands.after_run(path)
    print(
        f"emps: done in {stats['wall_s']:.1f} s, {stats['steps']} steps, "
        f"{stats['particle_steps_per_s'] / 1e6:.2f} M particle-steps/s "
        f"(compile included), {stats['reallocations']} neighbour reallocations"
    )
    weight = np.asarray(sim.state.bodies.mass) * cfg.physics.g
    unit = " per m of bridge" if p.dim == 2 else ""
    for line in bearings.summary(sim.state.bearings, p.dt, weight):
        print(f"emps: bearings{unit}: {line}")
    print(f"emps: results: {path}")
    if cfg.output.plot:
        pt = sim.state.particles
        png = plots.snapshot(
            np.asarray(pt.x),
            sim.particles.tag,
            np.asarray(pt.p),
            sim.time_of(sim.state.step),
            out_dir / "snapshot.png",
            cfg.name,
        )
        print(f"emps: plot: {png}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="emps", description="E-MPS particle solver in JAX"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser(
        "run", help="run a built-in case or a TOML file (default: dam_break_2d)"
    )
    run.add_argument(
        "case", nargs="?", help="built-in case name or path to a .toml file"
    )
    run.add_argument("--out", help="output directory (default: output.dir of the case)")
    run.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one configuration value (repeatable)",
    )
    run.add_argument(
        "--restart", metavar="RUN.h5", help="continue a run from its last frame"
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    sub.add_parser("cases", help="list the built-in cases")
    commands.add_parsers(sub)
    args = parser.parse_args(argv)
    try:
        if args.command == "cases":
            for name, text in config.builtin_cases().items():
                print(f"{name:20s} {text}")
            return 0
        if args.command in commands.COMMANDS:
            return commands.dispatch(args)
        return _run(args)
    except (config.ConfigError, ValueError) as e:
        print(f"emps: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
