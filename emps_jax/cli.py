"""The ``emps`` command: run a case, list the built-in cases, make surfaces
and pictures of a run file."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import commands, config


def _configuration(args) -> config.Config:
    """The run's configuration, loaded and validated before JAX is imported,
    so that a mistake in it is reported at once: the case or TOML file with
    ``--set``, or the configuration stored in the ``--restart`` run file."""
    from . import bridge

    if args.restart:
        cfg = commands.stored_config(args.restart, args.set)
    else:
        cfg = config.load(args.case, args.set)
    bridge.validate(cfg)
    return cfg


def _run(args) -> int:
    cfg = _configuration(args)
    if args.slabs < 1:
        raise ValueError(f"--slabs must be 1 or more, got {args.slabs}")
    if args.slabs > 1:  # on a CPU, as many host devices as slabs
        import os

        flag = f"--xla_force_host_platform_device_count={args.slabs}"
        if "xla_force_host_platform_device_count" not in os.environ.get(
            "XLA_FLAGS", ""
        ):
            os.environ["XLA_FLAGS"] = (
                f"{os.environ.get('XLA_FLAGS', '')} {flag}".strip()
            )
    if args.restart:  # refused at once if it would overwrite another run
        path = commands.continued_file(args.restart, args.out)
    import jax
    import numpy as np

    from . import bearings, bridge, io, plots, scene
    from .rollout import Simulation, SimulationError

    if args.restart:
        sim = Simulation.from_run(path, args.set)
        cfg = sim.cfg
        writer = io.RunWriter.append(path)
    else:
        sim = Simulation.from_config(cfg)
        path = Path(args.out or cfg.output.dir) / "run.h5"
        writer = io.RunWriter.create(
            path,
            cfg,
            sim.particles.tag,
            sim.dt,
            sim.save_every,
            cfg.numerics.dtype,
            sim.params.bodies,
            sim.particles.densities,
            sim.probes,
        )
    out_dir = path.parent
    engine = None
    if args.slabs > 1:
        from .sharded import Slabs

        engine = Slabs(args.slabs)
    dim, l0, c = sim.static.dim, sim.static.l0, sim.timing.c
    counts = ", ".join(f"{v} {k}" for k, v in sim.particles.counts.items())
    print(
        f"emps: {cfg.name}: {sim.n_particles} particles ({counts}), {dim}D, l0 = {l0:g} m, "
        f"dt = {sim.dt:.3g} s (c dt/l0 = {c * sim.dt / l0:.2f}), c = {c:.3g} m/s, "
        f"{sim.n_frames - sim.frame_index} frames of {sim.save_every} steps, {cfg.numerics.dtype}, "
        f"{jax.default_backend()}" + (f", {args.slabs} slabs" if args.slabs > 1 else "")
    )
    notes = (
        scene.tank_notes(cfg, sim.particles)
        + bridge.section_notes(cfg)
        + scene.precision_notes(cfg, sim.particles)
    )
    for note in notes:
        print(f"emps: {note}")
    try:
        stats = sim.run(
            on_frames=writer.write,
            progress=not args.quiet,
            on_probes=writer.write_probes,
            engine=engine,
        )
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
    dropped = int(sim.state.dropped)
    if dropped:
        fluid = sim.particles.counts.get("fluid", 0)
        print(
            f"emps: {dropped} fluid particle{'s' * (dropped != 1)} "
            f"({100 * dropped / fluid:.2g} % of the "
            f"fluid) left the domain and were dropped (numerics.on_escape = "
            f"{cfg.numerics.on_escape!r}; the run stops past numerics.max_dropped = "
            f"{cfg.numerics.max_dropped:g}); frames/dropped counts them per frame"
        )
    weight = np.asarray(sim.params.bodies.mass) * cfg.physics.g
    unit = " per m of bridge" if dim == 2 else ""
    for line in bearings.summary(
        sim.state.bearings, sim.params.bearings, sim.dt, weight
    ):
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
    run.add_argument(
        "--out",
        help="output directory (default: output.dir of the case); with --restart, "
        "the continued run is written to OUT/run.h5, a copy, and RUN.h5 is left as it was",
    )
    run.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one configuration value (repeatable)",
    )
    run.add_argument(
        "--restart",
        metavar="RUN.h5",
        help="continue a run from its last frame (appended to RUN.h5 unless --out)",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument(
        "--slabs",
        type=int,
        default=1,
        help="run across this many devices, the domain cut into slabs along x "
        "(on a CPU, as many host devices are made)",
    )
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
