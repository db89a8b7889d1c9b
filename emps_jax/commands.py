"""The post-processing subcommands of ``emps``: ``emps surface`` and
``emps render``, and the hook ``emps run`` calls when a run ends (the XDMF
files for ParaView). Heavy imports stay inside the functions, so that
``emps cases`` starts fast.

Errors a user can fix (a missing file, an HDF5 file that is not a run, a frame
out of range) raise ``ValueError`` (``io.RunFileError`` is one), which
``cli.main`` turns into a message and exit code 2.
"""

from __future__ import annotations

import argparse
from pathlib import Path

COMMANDS = ("surface", "render")

_FRAMES_HELP = (
    "frames: e.g. 0,10,-1 or 0:40:5 (slices, stop excluded) or all; "
    "negative counts from the end"
)


def after_run(path):
    """Called by ``emps run`` once the run file is closed, after success or an
    error stop: writes RUN.xdmf (and RUN_bodies.xdmf) beside it. Never raises."""
    from . import xdmf

    return xdmf.after_run(path)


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
    """Add ``surface`` and ``render`` to the ``emps`` subparsers ``sub``."""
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


def dispatch(args) -> int:
    """Run the subcommand ``args.command`` (one of ``COMMANDS``)."""
    return {"surface": _surface, "render": _render}[args.command](args)
