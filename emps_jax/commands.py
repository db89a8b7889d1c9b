"""The run-file subcommands of ``emps``: ``emps info``, ``emps surface`` and
``emps render``; what ``emps run`` needs of a run file before JAX is
imported (``stored_config``, ``continued_file``); and the hook ``emps run``
calls when a run ends (the XDMF files for ParaView). Heavy imports stay
inside the functions, so that ``emps cases`` and configuration errors
answer at once.

Errors a user can fix (a missing file, an HDF5 file that is not a run, a frame
out of range) raise ``ValueError`` (``io.RunFileError`` is one), which
``cli.main`` turns into a message and exit code 2.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from . import config

COMMANDS = ("info", "surface", "render")

_FRAMES_HELP = (
    "frames: e.g. 0,10,-1 or 0:40:5 (slices, stop excluded) or all; "
    "negative counts from the end"
)


def after_run(path):
    """Called by ``emps run`` once the run file is closed, after success or an
    error stop: writes RUN.xdmf (and RUN_bodies.xdmf) beside it. Never raises."""
    from . import xdmf

    return xdmf.after_run(path)


def stored_config(path, overrides=()) -> config.Config:
    """The configuration stored in the run file ``path`` with ``overrides``,
    validated, read with h5py alone (no JAX)."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no such run file: {path}")
    try:
        with h5py.File(path, "r") as f:
            text = str(f.attrs["config"])
    except (OSError, KeyError):
        raise ValueError(
            f"{path} is not an emps-jax run file (no stored configuration)"
        ) from None
    return config.from_stored(text, path, overrides)


def continued_file(restart, out) -> Path:
    """Where ``emps run --restart RESTART [--out OUT]`` writes: RESTART itself
    (appended), or OUT/run.h5, a copy of RESTART made now (RESTART is left
    as it was). An OUT/run.h5 that exists and is another file is refused:
    nothing already written is overwritten."""
    restart = Path(restart)
    if out is None:
        return restart
    target = Path(out) / "run.h5"
    if target.exists():
        if target.samefile(restart):
            return restart
        raise ValueError(
            f"--out {out}: {target} already exists; choose another directory or "
            f"remove it ({restart} is left as it was)"
        )
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy2(restart, target)
    return target


def _level(text: str) -> str:
    if text == "volume":
        return text
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"level must be a number in (0, 1) or 'volume', got {text!r}"
        ) from None
    if not 0 < v < 1:
        raise argparse.ArgumentTypeError(f"level must lie in (0, 1), got {v}")
    return text


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {v}")
    return v


def add_parsers(sub) -> None:
    """Add ``info``, ``surface`` and ``render`` to the ``emps`` subparsers ``sub``."""
    inf = sub.add_parser(
        "info",
        help="what a run file holds: case, particles, frames, bodies, bearings, probes",
    )
    inf.add_argument("run", metavar="RUN.h5")
    srf = sub.add_parser(
        "surface",
        help="free-surface meshes of a run (PLY in 3D, VTK lines in 2D) and surfaces.xdmf",
    )
    srf.add_argument("run", metavar="RUN.h5")
    srf.add_argument("--frames", help=_FRAMES_HELP + " (default: all)")
    srf.add_argument(
        "--out", help="output directory (default: surfaces/ beside RUN.h5)"
    )
    srf.add_argument(
        "--level",
        type=_level,
        default="0.5",
        help="iso-level of the fluid indicator (default 0.5), or 'volume' to enclose N l0^d",
    )
    srf.add_argument(
        "--radius", type=_positive, default=2.0, help="kernel radius in l0 (default 2)"
    )
    srf.add_argument(
        "--spacing",
        type=_positive,
        default=0.5,
        help="grid spacing in l0 (default 0.5)",
    )
    srf.add_argument(
        "--no-walls",
        action="store_true",
        help="treat the tank walls like free surfaces (default: mirror the fluid at them)",
    )
    srf.add_argument("--quiet", action="store_true", help="no progress bar")

    ren = sub.add_parser(
        "render", help="PNG snapshots, a GIF animation and force histories of a run"
    )
    ren.add_argument("run", metavar="RUN.h5")
    ren.add_argument("--out", help="output directory (default: render/ beside RUN.h5)")
    ren.add_argument(
        "--frames", help=_FRAMES_HELP + " (default: 5 spread over the run)"
    )
    ren.add_argument(
        "--color",
        choices=("pressure", "speed"),
        default="pressure",
        help="what colours the fluid (default pressure)",
    )
    ren.add_argument(
        "--style",
        choices=("particles", "surface"),
        help="particles coloured by --color, or (3D) shaded marching-cubes "
        "surfaces as in the paper (default: surface in 3D, particles in 2D)",
    )
    ren.add_argument("--no-animation", action="store_true", help="no GIF")
    ren.add_argument(
        "--fps", type=_positive, default=10.0, help="animation frames per second"
    )
    ren.add_argument("--quiet", action="store_true", help="no progress bar")


def _frames_of(args) -> list[int]:
    """Open the run (clear errors for a missing or foreign file) and turn
    ``--frames`` into indices (clear errors for frames out of range)."""
    from . import io
    from .selection import parse_frames

    with io.Run(args.run) as run:
        return parse_frames(args.frames, run.n_frames, args.run)


def _surface(args) -> int:
    from . import surface

    frames = _frames_of(args)
    level = args.level if args.level == "volume" else float(args.level)
    results = surface.run_surfaces(
        args.run,
        frames,
        args.out,
        level=level,
        radius=args.radius,
        spacing=args.spacing,
        progress=not args.quiet,
        walls=not args.no_walls,
    )
    for r in results:
        pm = r["particle_measure"]
        err = r["measure"] / pm - 1 if pm else 0.0
        print(
            f"emps: frame {r['frame']} t = {r['t']:.3f} s: encloses {r['measure']:.6g}, "
            f"N l0^d = {pm:.6g} ({100 * err:+.2f} %), level {r['level']:.3f}: {r['path']}"
        )
    out = Path(results[0]["path"]).parent
    print(f"emps: ParaView: {out / 'surfaces.xdmf'}")
    return 0


def _render(args) -> int:
    from . import render

    frames = _frames_of(args)
    out = render.render_run(
        args.run,
        args.out,
        frames if args.frames is not None else None,
        color=args.color,
        style=args.style,
        animation=not args.no_animation,
        fps=args.fps,
        progress=not args.quiet,
    )
    for p in out["snapshots"]:
        print(f"emps: snapshot: {p}")
    if out["animation"]:
        print(f"emps: animation: {out['animation']}")
    if out["forces"]:
        print(f"emps: forces: {out['forces']}")
    return 0


def info_lines(run) -> list[str]:
    """What the ``io.Run`` ``run`` holds, as lines of text: its case and
    settings, particles by tag, frames and their time span, each body with
    its bearing outcome, the probes."""
    import numpy as np

    from .state import TAG_NAMES

    try:
        cfg = run.config
        nu = cfg.numerics
        case = (
            f"case {cfg.name}, {run.dim}D, l0 = {run.l0:g} m, dt = {run.dt:.4g} s, "
            f"{nu.dtype}, scheme {nu.scheme}"
        )
    except ValueError as e:
        cfg, case = None, f"{run.dim}D, l0 = {run.l0:g} m ({e})"
    counts = np.bincount(run.tag.astype(int), minlength=len(TAG_NAMES))
    tags = ", ".join(f"{c} {n}" for n, c in zip(TAG_NAMES, counts, strict=True) if c)
    lines = [f"{run.path}: {case}", f"particles: {run.n_particles} ({tags})"]
    if run.n_frames:
        dropped = int(run.frame(-1).dropped)
        lines.append(
            f"frames: {run.n_frames}, t = {run.times[0]:.4g} to {run.times[-1]:.4g} s "
            f"(steps {int(run.steps[0])} to {run.last_step}, every {run.save_every})"
            + (f"; fluid particles dropped by the last: {dropped}" if dropped else "")
        )
    else:
        lines.append("frames: none")
    b = run.bodies
    unit = "N/m" if run.dim == 2 else "N"
    g = cfg.physics.g if cfg is not None else 9.81
    for k in range(len(b.get("mass", ()))):
        w = float(b["mass"][k]) * g
        line = (
            f"body {k}: mass {float(b['mass'][k]):.4g} kg{'/m' if run.dim == 2 else ''}"
        )
        failed = int(b["failed_step"][k])
        on_bearings = failed >= 0 or (run.n_frames and bool(b["held"][0, k]))
        if on_bearings and run.n_frames:
            up, side = (
                float(b["peak_uplift"][-1, k]),
                float(b["peak_horizontal"][-1, k]),
            )
            outcome = (
                f"bearings FAILED at t = {float(b['failed_time'][k]):.4g} s"
                if failed >= 0
                else "bearings held to the last frame"
            )
            line += (
                f", peak uplift {up:.4g} {unit} ({up / w:+.3f} W), peak horizontal "
                f"{side:.4g} {unit} ({side / w:.3f} W): {outcome}"
            )
        elif not on_bearings:
            line += ", free"
        lines.append(line)
    pr = run.probes
    if pr:
        t = pr["t"]
        span = f", t = {t[0]:.4g} to {t[-1]:.4g} s" if len(t) else ""
        lines.append(
            f"probes: {len(t)} samples of {int(pr['every'])} step(s){span}; "
            f"body loads at that rate"
            + (
                "; sensors "
                + ", ".join(
                    f"{n} ({k})" for n, k in zip(pr["names"], pr["kinds"], strict=True)
                )
                if pr["names"]
                else ""
            )
        )
    return lines


def _info(args) -> int:
    from . import io

    with io.Run(args.run) as run:
        for line in info_lines(run):
            print(line)
    return 0


def dispatch(args) -> int:
    """Run the subcommand ``args.command`` (one of ``COMMANDS``)."""
    return {"info": _info, "surface": _surface, "render": _render}[args.command](args)
